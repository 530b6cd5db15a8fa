"""Shared helpers of the unit tier: scenario builder, synthetic signals, an estimator driver.

Everything here is pure and fast (no sleeps, no network). Helpers are fixtures returning
plain functions, so test modules need no import path tricks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest
from wavetele.common.scenario import ControlSection, Scenario, scenario_from_dict


def _control_fields() -> set[str]:
    return {f.name for f in dataclasses.fields(ControlSection)}


def build_scenario(
    mode: str = "wave",
    *,
    delay: dict | float = 0.5,
    backward_delay: dict | float | None = None,
    duration_s: float = 6.0,
    rate_hz: float = 200.0,
    dof: int = 1,
    reference: dict | None = None,
    control: dict | None = None,
    network: dict | None = None,
    extra: dict | None = None,
) -> Scenario:
    """A small scenario from keyword arguments; a float delay is a constant profile.

    ``control`` keys the current ``ControlSection`` does not know are dropped (so tests keep
    working while optional knobs are added or renamed).
    """

    def profile(d):
        return {"kind": "constant", "value_s": float(d)} if isinstance(d, int | float) else d

    ctl = {"mode": mode, **(control or {})}
    known = _control_fields()
    ctl = {k: v for k, v in ctl.items() if k in known}
    net = network or {}
    fwd = {"delay": profile(delay), **net.get("forward", {})}
    bwd = {"delay": profile(delay if backward_delay is None else backward_delay), **net.get("backward", {})}
    data = {
        "run": {"duration_s": duration_s, "rate_hz": rate_hz, "dof": dof, "seed": 7},
        "control": ctl,
        "operator": {"reference": reference or {"kind": "square", "period_s": 4.0, "start_s": 0.2, "high_m": 0.1}},
        "network": {"seed": net.get("seed", 0), "forward": fwd, "backward": bwd},
    }
    for key, value in (extra or {}).items():
        data[key] = value
    return scenario_from_dict(data, source="<unit>")


@pytest.fixture
def make_scenario() -> Callable[..., Scenario]:
    return build_scenario


def smooth_noise(n: int, seed: int, dt: float = 0.001, tc: float = 0.2) -> np.ndarray:
    """First-order low-pass filtered white noise (a broadband, non-periodic excitation)."""
    rng = np.random.default_rng(seed)
    a = np.exp(-dt / tc)
    e = rng.normal(size=n) * np.sqrt(1 - a * a)
    out = np.empty(n)
    z = 0.0
    for i in range(n):
        z = a * z + e[i]
        out[i] = z
    return out


@pytest.fixture
def noise() -> Callable[..., np.ndarray]:
    return smooth_noise


def drive_estimator(est, x: np.ndarray, delay_ticks: np.ndarray, *, record: bool = False, lost: np.ndarray | None = None):
    """Feed ``est`` a stream ``x`` whose sample k arrives at tick k + delay_ticks[k] (zero-order hold
    of the newest arrival, as ``ReceivePort`` does). Returns the estimate after every tick if ``record``."""
    n = len(x)
    arrivals: dict[int, list[int]] = {}
    for k in range(n):
        if lost is None or not lost[k]:
            arrivals.setdefault(k + int(delay_ticks[k]), []).append(k)
    newest, held = -1, 0.0
    out = []
    for j in range(n):
        for k in arrivals.get(j, ()):
            est.on_packet(k, float(x[k]), float(delay_ticks[k]))
            if k > newest:
                newest, held = k, float(x[k])
        est.on_tick(j, held)
        if record:
            out.append(est.estimate().tau_s)
    return np.array(out) if record else est.estimate()


@pytest.fixture
def drive() -> Callable:
    return drive_estimator
