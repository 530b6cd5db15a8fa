"""Blackouts: windows of arrival time in which a link carries nothing.

One table combines three optional sources of windows (explicit, periodic, random); the
union of all of them is the blackout. Windows are half-open, [start, end), in seconds since
the session epoch, and are generated lazily in time order so periodic and random blackouts
go on forever.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from wavetele.common.config import param
from wavetele.common.network.streams import Impairment, generator

__all__ = ["BlackoutSchedule", "Blackouts", "blackout_windows", "iter_windows"]

Window = tuple[float, float]

_EXP_QUANTILE = math.log(1e6)  # 1 − 10⁻⁶ quantile of an exponential, in units of its mean


@dataclass(frozen=True)
class Blackouts:
    """Explicit, periodic and random blackout windows (any combination), and what happens in them."""

    policy: Literal["drop", "hold"] = param(
        "drop",
        "drop: packets arriving in a window are lost. hold: they wait and leave when the window ends, "
        "all together and in order (the delay counts from the window's end).",
    )
    windows: tuple[tuple[float, ...], ...] = param((), "Explicit windows [[start_s, end_s], …].", unit="s")
    period_s: float = param(0.0, "Period of periodic windows (0 = none).", unit="s", ge=0.0)
    duration_s: float = param(0.0, "Length of each periodic window.", unit="s", ge=0.0)
    offset_s: float = param(0.0, "Start of the first periodic window.", unit="s", ge=0.0)
    rate_per_s: float = param(0.0, "Mean number of random windows per second, Poisson starts (0 = none).", unit="1/s", ge=0.0)
    mean_duration_s: float = param(0.0, "Mean length of random windows (exponential).", unit="s", ge=0.0)

    def __post_init__(self) -> None:
        for w in self.windows:
            if len(w) != 2 or not 0 <= w[0] < w[1]:
                raise ValueError(f"each window must be [start_s, end_s] with 0 ≤ start_s < end_s, got {list(w)}")
        if (self.period_s > 0) != (self.duration_s > 0):
            raise ValueError("period_s and duration_s go together: set both (> 0) or neither")
        if self.duration_s >= self.period_s > 0:
            raise ValueError(f"duration_s {self.duration_s} must be below period_s {self.period_s}")
        if (self.rate_per_s > 0) != (self.mean_duration_s > 0):
            raise ValueError("rate_per_s and mean_duration_s go together: set both (> 0) or neither")

    def longest_window_s(self) -> float:
        """The longest single window (random ones: the 1 − 10⁻⁶ quantile of their length)."""
        explicit = max((w[1] - w[0] for w in self.windows), default=0.0)
        return max(explicit, self.duration_s, self.mean_duration_s * _EXP_QUANTILE)


def _periodic(cfg: Blackouts) -> Iterator[Window]:
    for k in itertools.count():
        start = cfg.offset_s + k * cfg.period_s
        yield start, start + cfg.duration_s


def _random(cfg: Blackouts, rng: np.random.Generator) -> Iterator[Window]:
    start = 0.0
    while True:
        start += rng.exponential(1.0 / cfg.rate_per_s)
        yield start, start + rng.exponential(cfg.mean_duration_s)


def _union(windows: Iterator[Window]) -> Iterator[Window]:
    """Merge overlapping or touching windows of a start-sorted stream."""
    current = next(windows, None)
    if current is None:
        return
    start, end = current
    for s, e in windows:
        if s <= end:
            end = max(end, e)
        else:
            yield start, end
            start, end = s, e
    yield start, end


def iter_windows(cfg: Blackouts, *, seed: int, direction: str) -> Iterator[Window]:
    """All merged windows in time order, exactly as a link with this seed and direction sees them."""
    sources: list[Iterator[Window]] = [iter(sorted((w[0], w[1]) for w in cfg.windows))]
    if cfg.period_s > 0:
        sources.append(_periodic(cfg))
    if cfg.rate_per_s > 0:
        sources.append(_random(cfg, generator(seed, direction, Impairment.BLACKOUT)))
    return _union(heapq.merge(*sources))


def blackout_windows(cfg: Blackouts, *, seed: int, direction: str, until_s: float) -> list[Window]:
    """The merged windows that start before ``until_s`` (for tests, plots and reports)."""
    return list(itertools.takewhile(lambda w: w[0] < until_s, iter_windows(cfg, seed=seed, direction=direction)))


class BlackoutSchedule:
    """Answers "is time t blacked out, and until when?" for non-decreasing t."""

    def __init__(self, cfg: Blackouts, *, seed: int, direction: str):
        self._windows = iter_windows(cfg, seed=seed, direction=direction)
        self._start, self._end = next(self._windows, (math.inf, math.inf))

    @property
    def empty(self) -> bool:
        """No window left: nothing is blacked out from now on."""
        return self._start == math.inf

    def end_if_inside(self, t: float) -> float | None:
        """The end of the window holding ``t``, or None when ``t`` is outside every window."""
        if t < self._start:
            return None
        while t >= self._end:
            self._start, self._end = next(self._windows, (math.inf, math.inf))
        return self._end if t >= self._start else None
