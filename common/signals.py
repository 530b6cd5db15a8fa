"""Operator reference trajectories: the paper's square wave, and sine, step and CSV profiles."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from wavetele.common.config import param
from wavetele.common.csvseries import read_series

RefFn = Callable[[float], float]

__all__ = ["CsvRef", "Reference", "SineRef", "SquareRef", "StepRef"]


@dataclass(frozen=True)
class SquareRef:
    """``low_m`` until ``start_s``, then alternating ``high_m`` / ``low_m`` every half period."""

    kind: Literal["square"] = "square"
    low_m: float = param(0.0, "Low level.", unit="m")
    high_m: float = param(0.1, "High level.", unit="m")
    period_s: float = param(20.0, "Period.", unit="s", gt=0.0)
    start_s: float = param(1.0, "Time of the first rising edge.", unit="s", ge=0.0)

    def build(self) -> RefFn:
        half = self.period_s / 2

        def fn(t: float) -> float:
            if t < self.start_s:
                return self.low_m
            return self.high_m if ((t - self.start_s) % self.period_s) < half else self.low_m

        return fn


@dataclass(frozen=True)
class SineRef:
    """``offset_m + amplitude_m·sin(2π(t − start_s)/period_s)`` after ``start_s``."""

    kind: Literal["sine"] = "sine"
    offset_m: float = param(0.0, "Centre.", unit="m")
    amplitude_m: float = param(0.1, "Amplitude.", unit="m", ge=0.0)
    period_s: float = param(10.0, "Period.", unit="s", gt=0.0)
    start_s: float = param(0.0, "Start time.", unit="s", ge=0.0)

    def build(self) -> RefFn:
        w = 2 * math.pi / self.period_s

        def fn(t: float) -> float:
            return self.offset_m + (self.amplitude_m * math.sin(w * (t - self.start_s)) if t >= self.start_s else 0.0)

        return fn


@dataclass(frozen=True)
class StepRef:
    """``before_m`` until ``at_s``, then ``after_m``."""

    kind: Literal["step"] = "step"
    before_m: float = param(0.0, "Level before the step.", unit="m")
    after_m: float = param(0.1, "Level after the step.", unit="m")
    at_s: float = param(1.0, "Time of the step.", unit="s", ge=0.0)

    def build(self) -> RefFn:
        return lambda t: self.after_m if t >= self.at_s else self.before_m


@dataclass(frozen=True)
class CsvRef:
    """A scripted profile from a ``time_s,position_m`` CSV, linear between samples, held after."""

    kind: Literal["csv"] = "csv"
    path: str = param("", "CSV file of time_s,position_m lines.")

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError("path must name a CSV file")

    def build(self) -> RefFn:
        t, y, missing = read_series(self.path)
        t, y = t[~missing], y[~missing]
        return lambda tt: float(np.interp(tt, t, y))


Reference = SquareRef | SineRef | StepRef | CsvRef
