"""Mode pd-delay: with the damping chosen from the delay bound, bounded and converging under delay."""

from __future__ import annotations

import numpy as np
import pytest
from wavetele.common.metrics import compute_metrics
from wavetele.common.schemes.pd_delay import pd_dampings

from wavetele.sim.lockstep import simulate

DELAYS = {
    "constant 1 s": ("{kind='constant', value_s=1.0}", 1.0),
    "sine 0.4–1.2 s": ("{kind='sine', mean_s=0.8, amplitude_s=0.4, period_s=3.0}", 1.2),
    "square 0.3–1.2 s": ("{kind='square', low_s=0.3, high_s=1.2, period_s=5.0}", 1.2),  # jumps: stalls and bursts
}


def test_damping_satisfies_the_stability_condition(scenario):
    """4·B_m·B_s > (T̄_m² + T̄_s²)·K_m·K_s (Nuño et al.), by the margin, with B_m/B_s = the ratio."""
    for ratio in (0.5, 1.0, 3.0):
        sc = scenario("scheme-pd-delay", f"control.schemes.pd_delay.damping_ratio={ratio}")
        p = sc.control.schemes.pd_delay
        b_m, b_s = pd_dampings(sc)
        bound = 2 * p.delay_bound_s**2 * p.kp_n_m**2
        assert 4 * b_m * b_s == pytest.approx(p.margin * bound)
        assert 4 * b_m * b_s > bound and b_m / b_s == pytest.approx(ratio)


@pytest.mark.parametrize("name", list(DELAYS))
def test_bounded_and_converging(scenario, name):
    """A step of the operator's reference: positions bounded, then master and slave at rest, together, at it."""
    delay, bound = DELAYS[name]
    sc = scenario(
        "scheme-pd-delay",
        "run.duration_s=40",
        "run.rate_hz=200",
        f"control.schemes.pd_delay.delay_bound_s={bound}",
        "operator.reference={kind='step', before_m=0.0, after_m=0.1, at_s=1.0}",
        f"network.forward.delay={delay}",
        f"network.backward.delay={delay}",
    )
    s = simulate(sc).series
    m = compute_metrics(s, mode="pd-delay", max_position_m=1.0, growth_ratio=2.0)
    assert m["stable"] and m["max_abs_position"] < 0.15
    last = slice(-int(5 * sc.run.rate_hz), None)  # the last 5 s
    assert np.max(np.abs(s["master.x"][last] - s["slave.x"][last])) < 1e-3
    assert np.max(np.abs(s["slave.x"][last] - 0.1)) < 2e-3
    assert np.max(np.abs(s["slave.v"][last])) < 1e-3 and np.max(np.abs(s["master.v"][last])) < 1e-3
