"""Mode energy-monitor: the wave energy passed on never exceeds the wave energy sent (+ the reserve)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wavetele.common.metrics import compute_metrics
from wavetele.common.schemes.energy_monitor import EnergyMonitor
from wavetele.common.schemes.shaping import shaped_wave

from wavetele.sim.lockstep import simulate

DT = 0.001
RESERVE = 0.005


def _run(stream, w, delay, *, lost=None, monitor: EnergyMonitor):
    used, sent, gain = [], [], []
    total = 0.0
    for port in stream(w, delay, lost=lost):
        wi = shaped_wave(monitor, port)
        total += 0.5 * wi * wi * DT
        used.append(total)
        sent.append(monitor.sent(port))
        gain.append(monitor.gain)
    return np.array(used), np.array(sent), np.array(gain)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])  # a pure function
@given(
    seed=st.integers(0, 2**31 - 1),
    jump_s=st.floats(0.05, 1.0),
    ramp=st.floats(-0.5, 0.9),
    loss=st.floats(0.0, 0.3),
)
def test_used_wave_energy_never_exceeds_sent_plus_reserve(stream, seed, jump_s, ramp, loss):
    """The defining property, at every tick, for stalls, bursts, ramps and losses (FIFO link)."""
    n = 3500
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    w = 0.3 * np.sin(2 * np.pi * 1.3 * t) + 0.1 * rng.normal(size=n)
    delay = 0.3 + jump_s * (t > 1.0) - jump_s * (t > 2.5) + np.clip(ramp * (t - 3.0), -0.25, 0.5) * (t > 3.0)
    used, sent, gain = _run(stream, w, delay, lost=rng.random(n) < loss, monitor=EnergyMonitor(DT, RESERVE, 0.5, 1.5))
    assert np.all(used <= sent + RESERVE + 1e-12), float(np.max(used - sent))
    assert np.all(gain <= 1.5 + 1e-12)


def test_constant_delay_passes_the_wave_unchanged(stream):
    n = 3000
    t = np.arange(n) * DT
    w = 0.3 * np.sin(2 * np.pi * t) + 0.05
    _, _, gain = _run(stream, w, np.full(n, 0.2), monitor=EnergyMonitor(DT, RESERVE, 0.5, 1.5))
    assert np.allclose(gain[250:], 1.0)


def test_held_back_energy_is_given_back(stream):
    """A stall cuts the replayed hold once the reserve is spent; losses leave a balance that is refunded."""
    n = 6000
    t = np.arange(n) * DT
    w = np.full(n, 0.3)
    delay = 0.1 + 0.5 * (t > 1.0)
    lost = (t > 3.0) & (t < 3.3)
    used, sent, gain = _run(stream, w, delay, lost=lost, monitor=EnergyMonitor(DT, RESERVE, 0.5, 1.5))
    stall = (t > 1.1 + RESERVE / (0.5 * 0.3**2 * DT) * DT + 0.01) & (t < 1.55)  # after the reserve is spent
    assert np.all(gain[stall] < 1e-3)
    resumed = int(3.9 / DT)  # packets sent from 3.3 s on arrive 0.6 s later, with the lost ones' energy in e_wave
    refund = (t > 3.91) & (t < 4.3)
    assert np.all(gain[refund] > 1.0) and np.all(gain[refund] <= 1.5)
    assert sent[-1] - used[-1] < 0.05 * (sent[resumed] - used[resumed])  # the balance is mostly returned


def test_energy_monitor_scenario_keeps_the_channel_passive(scenario):
    sc = scenario("scheme-energy-monitor", "run.duration_s=25", "run.rate_hz=500")
    m = compute_metrics(simulate(sc).series, mode="energy-monitor", max_position_m=1.0, growth_ratio=2.0)
    assert m["stable"]
    assert m["channel_energy_min"] >= -2 * RESERVE  # each port may overdraw by its reserve
