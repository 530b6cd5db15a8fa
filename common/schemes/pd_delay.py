"""Mode ``pd-delay``: the P+d controller — springs to the delayed remote positions plus local damping.

E. Nuño, L. Basañez, R. Ortega, M. W. Spong, "Position tracking for non-linear
teleoperators with variable time delay", IJRR 28(7), 2009; E. Nuño, L. Basañez,
R. Ortega, "Passivity-based control for bilateral teleoperation: a tutorial",
Automatica 47(3), 2011 (the P+d controller with variable delays).

    master: ``F_m = −K(x_m − x_s(t − T_s(t))) − B_m·ẋ_m``,  slave: ``F_s = −K(x_s − x_m(t − T_m(t))) − B_s·ẋ_s``

Each side sends its velocity as ``w``; the packet's integral ``W = Σ w·Δt`` is then its
position, delayed by whatever the network did to that packet, and robust to loss (the
integral is cumulative). The condition used (the tutorial's P+d proposition, from the
Lyapunov function ``Σ ½ẋᵢᵀMᵢẋᵢ/Kᵢ + ½|x_m − x_s|²`` and the bound
``∫ẋᵀ∫_{t−T}^{t}ẏ ≤ α/2‖ẋ‖² + T̄²/(2α)‖ẏ‖²``) is: for delays bounded by T̄_m, T̄_s,

    ``4·B_m·B_s > (T̄_m² + T̄_s²)·K_m·K_s``

guarantees bounded velocities and position error, and both converge to zero when the
human and the environment are passive and accelerations bounded. No bound on dT/dt is
needed. We take ``K_m = K_s = K``, ``T̄_m = T̄_s = T̄`` (``delay_bound_s``), and choose the
damping product ``margin`` times the bound with ``B_m/B_s = damping_ratio``:

    ``B_s = T̄·K·√(margin / (2·ratio))``,  ``B_m = ratio·B_s``.

The plants' own viscous damping is not counted (it only adds to B). Energy accounting:
the channel is the delayed spring, so a port's power into it is ``ẋ·K(x − x̂_remote)``
(the local damper is outside the channel). Without delay the channel energy is the
spring's ``½K|x_m − x_s|²``; with delay it can go negative — P+d is not a passive channel,
its stability comes from the damping that dominates the delay, which is what the
condition states.
"""

from __future__ import annotations

import math

from wavetele.common.control import MasterCoupler, SlaveCoupler
from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario
from wavetele.common.schemes import register
from wavetele.common.waves import Impedance, Vec, clip_norm, dot, zeros

__all__ = ["PdDelayMaster", "PdDelaySlave", "pd_dampings"]


def pd_dampings(sc: Scenario) -> tuple[float, float]:
    """``(B_m, B_s)`` from the delay bound: ``4·B_m·B_s = margin·2T̄²K²``, ``B_m = ratio·B_s``."""
    p = sc.control.schemes.pd_delay
    b_s = p.delay_bound_s * p.kp_n_m * math.sqrt(p.margin / (2.0 * p.damping_ratio))
    return p.damping_ratio * b_s, b_s


class PdDelayMaster(MasterCoupler):
    """Feels ``K(x_m − x_s(t − T)) + B_m·ẋ_m``; sends ẋ_m (its integral is x_m)."""

    def __init__(self, sc: Scenario):
        self.k = sc.control.schemes.pd_delay.kp_n_m
        self.b = pd_dampings(sc)[0]
        self.force_limit = sc.master.force_limit_n
        self.w_used = zeros(sc.run.dof)

    def step(self, x_m: Vec, v_m: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec]:
        self.w_used = rx.w
        f = clip_norm(self.k * (x_m - rx.W) + self.b * v_m, self.force_limit)
        self.power_in = dot(v_m, f) - self.b * dot(v_m, v_m)  # the spring's share (damping is local)
        return f, v_m


class PdDelaySlave(SlaveCoupler):
    """Actuates ``K(x_m(t − T) − x_s) − B_s·ẋ_s``; sends ẋ_s (its integral is x_s)."""

    def __init__(self, sc: Scenario):
        self.k = sc.control.schemes.pd_delay.kp_n_m
        self.b = pd_dampings(sc)[1]
        self.force_limit = sc.slave.force_limit_n
        self.w_used = zeros(sc.run.dof)
        self.x_d = zeros(sc.run.dof)

    def step(self, x_s: Vec, v_s: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec, Vec]:
        self.w_used = rx.w
        self.x_d = rx.W
        force = clip_norm(self.k * (rx.W - x_s) - self.b * v_s, self.force_limit)
        self.power_in = -dot(v_s, force) - self.b * dot(v_s, v_s)  # −ẋ_s·(spring share)
        return force, v_s, rx.w


def _master(sc: Scenario, z: Impedance) -> PdDelayMaster:
    return PdDelayMaster(sc)


def _slave(sc: Scenario, z: Impedance) -> PdDelaySlave:
    return PdDelaySlave(sc)


register("pd-delay", _master, _slave)
