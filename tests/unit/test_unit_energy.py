"""Passivity of a pure delay (paper eq. 6–8) and the channel energy of simulated wave runs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wavetele.common.energy import PortEnergy, stored_in_flight

from wavetele.sim.lockstep import simulate

FAST = settings(max_examples=100, deadline=None)
DT = 0.001


def _delay_line(u: np.ndarray, delay: int) -> np.ndarray:
    """v(t) = u(t − T): zero before the first wave arrives."""
    v = np.zeros_like(u)
    if delay < len(u):
        v[delay:] = u[: len(u) - delay]
    return v


@FAST
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=400),
    st.integers(0, 60),
)
def test_pure_delay_is_passive_and_stores_eq8(samples, delay):
    u = np.array(samples)
    v = _delay_line(u, delay)
    port = PortEnergy(DT)
    sent, received = [], []
    for a, c in zip(u, v, strict=True):
        port.step(0.0, float(a), float(c))
        sent.append(port.e_wave_sent)
        received.append(port.e_wave_received)
    sent, received = np.array(sent), np.array(received)
    scale = max(float(sent[-1]), 1e-300)
    # eq. 6: the energy out never exceeds the energy in (E_store(0) = 0)
    assert np.all(received <= sent + 1e-12 * scale)
    # eq. 8: what is stored is exactly the energy of the waves in flight
    stored = sent - received
    np.testing.assert_allclose(stored, stored_in_flight(sent, np.full(len(u), delay)), rtol=1e-9, atol=1e-12 * scale)
    assert np.all(stored >= -1e-12 * scale)


@FAST
@given(st.integers(1, 4), st.integers(0, 40), st.integers(0, 2**32 - 1))
def test_pure_delay_vector_waves(dof, delay, seed):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(300, dof)) * 5
    v = np.zeros_like(u)
    v[delay:] = u[: len(u) - delay] if delay < len(u) else v[delay:]
    port = PortEnergy(DT)
    sent = []
    for a, c in zip(u, v, strict=True):
        port.step(0.0, a, c)
        sent.append(port.e_wave_sent)
    direct = np.cumsum(0.5 * np.sum(u * u, axis=1) * DT)
    np.testing.assert_allclose(sent, direct, rtol=1e-9)
    assert port.e_wave_received <= port.e_wave_sent * (1 + 1e-12)
    np.testing.assert_allclose(
        port.e_wave_sent - port.e_wave_received, stored_in_flight(np.array(sent), np.full(300, delay))[-1], rtol=1e-9, atol=1e-15
    )


def test_port_energy_splits_positive_and_negative_power():
    port = PortEnergy(0.5)
    for p in (2.0, -1.0, 4.0, -3.0, 0.0):
        port.step(p, 0.0, 0.0)
    assert port.e_in == pytest.approx(3.0)
    assert port.e_out == pytest.approx(2.0)
    assert port.net == pytest.approx(1.0)


def _channel_energy(series) -> np.ndarray:
    return series["master.e_in"] - series["master.e_out"] + series["slave.e_in"] - series["slave.e_out"]


@pytest.mark.parametrize(
    ("matched", "dof", "b", "delays", "environment"),
    [
        (False, 1, 10.0, (0.5, 0.5), None),
        (True, 1, 10.0, (0.5, 0.5), None),
        (False, 1, 2.0, (1.3, 0.2), {"kind": "wall", "position_m": 0.05}),
        (True, 1, 40.0, (0.0, 0.0), {"kind": "wall", "position_m": 0.03}),
        (False, 2, [[10.0, 2.0], [2.0, 5.0]], (0.4, 0.7), None),
        (True, 2, [[10.0, -3.0], [-3.0, 8.0]], (0.4, 0.4), {"kind": "wall", "position_m": 0.02, "axis": 1}),
    ],
)
def test_wave_channel_energy_never_negative_under_constant_delay(make_scenario, matched, dof, b, delays, environment):
    """Eq. 6 in the simulator: with a constant delay the channel (sum of both ports' net energy
    into it) stores energy and never gives out more than it was given."""
    extra = {"environment": environment} if environment else None
    sc = make_scenario(
        "wave",
        delay=delays[0],
        backward_delay=delays[1],
        duration_s=8.0,
        dof=dof,
        control={"b": b, "impedance_matching": matched},
        extra=extra,
    )
    s = simulate(sc).series
    e = _channel_energy(s)
    scale = float(np.max(s["master.e_in"] + s["slave.e_in"]))
    assert scale > 1e-6, "the run must actually exchange energy"
    assert np.min(e) >= -1e-9 * scale
    # the stored energy is the energy of the waves in flight in both directions (eq. 8)
    in_flight = (s["master.e_wave_sent"] - s["slave.e_wave_received"]) + (s["slave.e_wave_sent"] - s["master.e_wave_received"])
    np.testing.assert_allclose(e, in_flight, rtol=1e-6, atol=1e-9 * scale)
