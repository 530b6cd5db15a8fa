"""σ by rule: σ = −κ·√(kp/m), and the loop it sets, dΔ/dt = σΔ (Δ decays at the plant's bandwidth)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wavetele.common.compensator import WaveIntegralCompensator
from wavetele.common.sigma_rule import SigmaRule


def test_rule_is_the_bandwidth_of_each_sides_plant(scenario):
    sc = scenario("paper-fig9", "control.sigma_rule_factor=1.5")
    slave = SigmaRule.for_side(sc, "slave")
    assert slave.omega == pytest.approx(math.sqrt(sc.slave.kp_n_m / sc.slave.mass_kg))
    assert slave.value == pytest.approx(-1.5 * slave.omega)
    assert slave.sigma(5.0, 0.3) == slave.sigma(0.5, -0.3) == slave.value  # no dependence on τ̂ or its trend


def test_rule_is_clamped_to_the_discrete_loop(scenario):
    sc = scenario("paper-fig9", "control.sigma_rule_factor=100", "slave.kp_n_m=1e6", "run.rate_hz=100")
    assert SigmaRule.for_side(sc, "slave").value == pytest.approx(-1.0 / sc.dt)


def test_delta_decays_at_the_rule_rate(scenario):
    """A constant delay after a 1 s stall: Δ (left by the replayed hold) returns as e^{σt}, σ = the rule."""
    sc = scenario("paper-fig9")
    sigma = SigmaRule.for_side(sc, "slave").value
    dt = 0.001
    comp = WaveIntegralCompensator(1, dt, limit=1e9, delta_limit=1.0)
    u_hat, integral = 0.2, 0.0
    deltas = []
    for j in range(3000):
        stalled = 500 <= j < 1500  # the held sample is replayed: the sender's integral does not advance
        integral += 0.0 if stalled else u_hat * dt
        comp.step(u_hat, integral, sigma if j >= 1500 else 0.0)
        deltas.append(comp.delta)
    d = np.abs(np.array(deltas))
    t_half = math.log(2) / -sigma
    assert d[1500] == pytest.approx(u_hat * 1.0, rel=0.01)  # the stall left Δ ≈ û·1 s
    assert d[1500 + round(t_half / dt)] == pytest.approx(d[1500] / 2, rel=0.02)
