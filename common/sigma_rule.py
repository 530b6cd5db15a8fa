"""σ by rule (the paper's open question, §IV.C and §V): σ = −κ·ω, ω the closed-loop bandwidth of the side's plant.

Why. With Δ integrated over the *corrected* wave (see :mod:`common.compensator`), each tick
``Δ ← Δ + (W_received − W_before) − (û + c)·Δt`` with the correction ``c = −σΔ``; the
received integral advances by ``û·Δt`` except where the channel distorts (held samples
of a growing delay, skipped samples of a falling one, losses). So

    ``dΔ/dt = σ·Δ + d(t)``,  d = the distortion rate,

a first-order loop with time constant 1/|σ| for σ < 0 (σ > 0 is unstable: the tuned
table never picks it, and ``tune-sigma``'s data says σ ≤ 0 always wins). Δ is a position
error of the commanded trajectory in wave units (ẋ_sd = √(2/b)·u, matched: 1/√(2b)), and
the slave follows the commanded trajectory through its PD loop, whose bandwidth is
``ω = √(kp/m)``. Removing Δ faster than ω buys nothing the plant can follow — the slave
position still lags by ~1/ω — while it sharpens the correction kicks (bounded by
``correction_limit``) and makes them follow every lost packet; removing it slower leaves
position error the plant could have removed. Hence

    ``σ = −κ·√(kp/m)``,  κ = ``control.sigma_rule_factor`` (1 by default),

independent of the identified delay: the distortion d depends on it, the loop that
rejects it does not.

What it does not do is keep the channel passive. A delay change of ΔT displaces the
integral by ``Δ₀ ≈ û·ΔT``; the correction that removes it, ``c = |σ|·Δ₀·e^{−|σ|t}``,
carries ``∫½c² dt = ¼|σ|·Δ₀²`` of its own energy, which grows with |σ| while the energy
the change displaced, ``½û²·ΔT``, does not. Measured on the paper-fig9 plant (five
variants each): tracking stops improving at ``|σ| = ω`` (0.0123 m for σ = −10, −20,
−40), the channel's lowest energy keeps falling (−0.14, −0.20, −0.25 J), and the
passivity-constrained tuned table stays near σ = −2 (0.0158 m, never below 0 J). A cap
``|σ| ≤ 2/ΔT`` from the identified trend was tried and does not help: the correction is
spent within 1/|σ| of the jump, before τ̂ has re-acquired. Passivity needs a per-tick
guard on the corrected wave's energy (the ``energy-monitor`` bound), not a different σ.

On the master side (``compensate = "both"``) the plant
is the device held by the hand, ``ω = √(k_hand/m_master)``. The discrete loop needs
``|σ|·Δt < 1`` (beyond, Δ overshoots sign every tick); the rule is clamped there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wavetele.common.scenario import Scenario

__all__ = ["SigmaRule"]


@dataclass(frozen=True)
class SigmaRule:
    """A σ computed once from the plant; ``sigma(τ̂, dτ̂/dt)`` has the schedule's signature."""

    value: float  # −κω, 1/s
    omega: float  # the bandwidth it was derived from, rad/s

    @classmethod
    def for_side(cls, sc: Scenario, side: str) -> SigmaRule:
        """The rule for the ``"slave"`` (robot PD: kp, m) or ``"master"`` (hand stiffness, device mass)."""
        if side == "slave":
            k, m = sc.slave.kp_n_m, sc.slave.mass_kg
        else:
            k, m = sc.operator.kp_n_m, sc.master.mass_kg
        omega = math.sqrt(k / m)
        return cls(max(-sc.control.sigma_rule_factor * omega, -1.0 / sc.dt), omega)

    def sigma(self, tau_s: float, rate: float) -> float:
        return self.value
