"""Mode lcs: the gain f² ≤ 1 − dT/dt keeps the wave channel from creating energy when the delay rises."""

from __future__ import annotations

import numpy as np
import pytest
from wavetele.common.metrics import compute_metrics
from wavetele.common.schemes.lcs import LcsGain
from wavetele.common.schemes.shaping import shaped_wave

from wavetele.sim.lockstep import simulate

DT = 0.001
WINDOW_S = 0.05


def _delivered_vs_sent(stream, w, delay_s, gain: LcsGain | None):
    """Cumulative wave energy the port passed on, and what was sent up to the sample it holds, per tick."""
    used, sent, fs = [], [], []
    total = 0.0
    for port in stream(w, delay_s):
        wi = port.w if gain is None else shaped_wave(gain, port)
        total += 0.5 * wi * wi * DT
        used.append(total)
        sent.append(0.0 if port.held is None else port.held.e_wave)
        fs.append(1.0 if gain is None else gain.f)
    return np.array(used), np.array(sent), np.array(fs)


def _signal(n: int, seed: int) -> np.ndarray:
    t = np.arange(n) * DT
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0, 2 * np.pi, 3)
    return 0.4 * np.sin(2 * np.pi * 0.7 * t + phases[0]) + 0.2 * np.sin(2 * np.pi * 2.3 * t + phases[1]) + 0.1


@pytest.mark.parametrize("rate", [0.2, 0.5, 0.9])
def test_rising_delay_delivers_no_more_energy_than_sent(stream, rate):
    """The defining property: ∫½(f·ŵ)² ≤ ∫½w² (up to the window's lag); the bare hold exceeds it by 1/(1 − Ṫ)."""
    n = 8000
    w = _signal(n, seed=int(rate * 10))
    delay = 0.2 + rate * np.clip(np.arange(n) * DT - 1.0, 0.0, 3.0)  # constant, then rising at `rate` for 3 s
    used, sent, f = _delivered_vs_sent(stream, w, delay, LcsGain(DT, WINDOW_S, 1.0))
    bound = WINDOW_S * 0.5 * float(np.max(w * w))  # M·Δt·max ½ŵ²: the moving average's lag
    assert np.all(used <= sent + bound), float(np.max(used - sent))
    # T rises by `rate` per second of *sender* time, so by rate/(1 + rate) per second of receiver time
    t = np.arange(n) * DT
    during = (t > 1.2 + 0.2) & (t < 4.2 + 3 * rate - 0.2)
    assert np.allclose(f[during] ** 2, 1.0 - rate / (1.0 + rate), atol=0.03)  # f² = 1 − dT/dt
    bare_used, bare_sent, _ = _delivered_vs_sent(stream, w, delay, None)
    ramp = (t >= 1.0) & (t < 4.0)  # sender samples sent while T rises: each is held 1 + rate ticks
    created = rate * float(np.sum(0.5 * w[ramp] ** 2 * DT))
    assert bare_used[-1] - bare_sent[-1] > 0.8 * created  # without f the stretched stream creates energy


def test_constant_delay_is_plain_wave_control(stream):
    n = 3000
    w = _signal(n, seed=3)
    _, _, f = _delivered_vs_sent(stream, w, np.full(n, 0.3), LcsGain(DT, WINDOW_S, 1.0))
    assert np.all(f[400:] == 1.0)


def test_stall_zeroes_the_held_wave_and_a_burst_is_not_amplified(stream):
    """A step up is a stall (T grows at rate 1: f → 0); a step down a burst (rate ≫ 1: f capped at f_max)."""
    n = 5000
    w = np.full(n, 0.3)
    t = np.arange(n) * DT
    delay = np.where(t < 1.0, 0.2, 1.2) - np.where(t >= 3.0, 1.0, 0.0)
    _, _, f = _delivered_vs_sent(stream, w, delay, LcsGain(DT, WINDOW_S, 1.0))
    stall = (t > 1.2 + WINDOW_S + 0.01) & (t < 2.2)
    assert np.all(f[stall] == 0.0)
    assert np.max(f) <= 1.0


def test_lcs_scenario_keeps_the_channel_passive(scenario):
    sc = scenario("scheme-lcs", "run.duration_s=25", "run.rate_hz=500")
    r = simulate(sc)
    m = compute_metrics(r.series, mode="lcs", max_position_m=1.0, growth_ratio=2.0)
    assert m["stable"]
    assert m["channel_energy_min"] >= -1e-3
