"""Mode tdpa: after the passivity controllers act, neither observer's energy is below zero."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wavetele.common.metrics import compute_metrics
from wavetele.common.schemes.tdpa import TdpaMaster, TdpaSlave

from wavetele.sim.lockstep import simulate


@dataclass
class _Held:
    e_in: float


@dataclass
class _Port:
    """What the couplers read of a receive port: the held packet's e_in, its w and W."""

    held: _Held | None
    w: float = 0.0
    W: float = 0.0


def _drive(coupler, seed: int, n: int, pay: float) -> tuple[list[float], int]:
    """Random motion and remote messages; returns the observer's W after every tick and the ticks the controller acted."""
    rng = np.random.default_rng(seed)
    port = _Port(None)
    e_remote = 0.0
    x = v = 0.0
    out = []
    acted = 0
    for i in range(n):
        if i > 20:  # packets start arriving; the remote puts energy in now and then
            e_remote += pay * max(0.0, rng.normal()) * 1e-3
            port = _Port(_Held(e_remote), float(rng.normal(0, 0.3)), float(rng.normal(0, 0.1)))
        v = float(np.clip(v + rng.normal(0, 0.05), -1, 1)) if rng.random() > 0.05 else float(rng.normal(0, 1e-4))
        x += v * 1e-3
        coupler.step(x, v, port, 0.0)
        acted += (coupler.beta != 0.0) if isinstance(coupler, TdpaMaster) else (coupler.scale != 1.0)
        out.append(coupler.observer.available(port))
    return out, acted


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])  # a pure function
@given(seed=st.integers(0, 2**31 - 1), pay=st.floats(0.0, 2.0), master=st.booleans())
def test_observer_never_negative_after_the_controller(scenario, seed, pay, master):
    """The defining property, for either port, any motion, any remote energy (also none, and tiny |v|)."""
    sc = scenario("scheme-tdpa")
    coupler = TdpaMaster(sc) if master else TdpaSlave(sc)
    w, _ = _drive(coupler, seed, 1500, pay)
    assert min(w) >= -1e-12


@pytest.mark.parametrize("master", [True, False])
def test_without_remote_energy_the_controller_must_act(scenario, master):
    sc = scenario("scheme-tdpa")
    coupler = TdpaMaster(sc) if master else TdpaSlave(sc)
    w, acted = _drive(coupler, 5, 1500, 0.0)
    assert acted > 50 and min(w) >= -1e-12


@pytest.mark.parametrize("master", [True, False])
def test_controller_acts_only_when_needed(scenario, master):
    """With energy to spare the ports are untouched (β = 0, c = 1): TDPA costs nothing when passive."""
    sc = scenario("scheme-tdpa", "control.schemes.tdpa.initial_energy_j=1000.0")
    coupler = TdpaMaster(sc) if master else TdpaSlave(sc)
    _, acted = _drive(coupler, 3, 1500, 0.0)
    assert acted == 0


def test_tdpa_scenario_is_stable_and_the_channel_bounded(scenario):
    """On Fig. 9's step+square delay: stable, and the channel never gives out more than the 2E₀ credit."""
    sc = scenario("scheme-tdpa", "run.duration_s=25", "run.rate_hz=500")
    m = compute_metrics(simulate(sc).series, mode="tdpa", max_position_m=1.0, growth_ratio=2.0)
    assert m["stable"]
    assert m["channel_energy_min"] >= -2 * sc.control.schemes.tdpa.initial_energy_j - 1e-9


def test_power_mode_is_the_unstable_reference(scenario):
    """The same plant with plain position–force coupling is what TDPA must rescue (it diverges)."""
    sc = scenario("scheme-tdpa", "control.mode='power'", "run.rate_hz=500", "run.duration_s=60")
    m = compute_metrics(simulate(sc).series, mode="power", max_position_m=1.0, growth_ratio=2.0)
    assert not m["stable"]
