"""Mode ``tdpa``: the two-port Time Domain Passivity Approach on a position–position channel.

J.-H. Ryu, D.-S. Kwon, B. Hannaford, "Stable teleoperation with time-domain passivity
control", IEEE T-RA 20(2), 2004; J.-H. Ryu, J. Artigas, C. Preusche, "A passivity-based
controller for bilateral teleoperation with time-varying delay", Mechatronics 20, 2010;
J. Artigas, J.-H. Ryu, C. Preusche, "Time domain passivity control for position–position
teleoperation architectures", Presence 19(5), 2010, and "Position drift compensation in
time domain passivity based teleoperation", IROS 2010.

Architecture (position–position): each side sends its velocity, so the packet integral
W is its position. The master feels a spring to the delayed slave position,
``F_m = K(x_m − x_s(t − T))``; the slave's PD tracks a commanded trajectory x_d built from
the delayed master motion. Position–position rather than the ``power`` mode's
position–force: there the operator pays for the slave's motion only when the slave's
force comes back, a round trip later, when a stepping operator has stopped — and the
slave, allowed to spend only what was paid, would never move. Here the operator pays
against the spring as the master moves.

Each port meters its energy into the channel, split into ``E_in`` (positive power) and
``E_out``; the packets carry the sender's cumulative ``e_in``. The channel is passive
iff neither side takes out more than the other put in:

    master observer ``W_M = E₀ + E_in^S(t − T) − E_out^M(t) ≥ 0``,  slave ``W_S = E₀ + E_in^M(t − T) − E_out^S(t) ≥ 0``

(``E_in(t − T)`` is simply the value in the held packet, so a varying T is handled as it
comes). Summed, the channel energy is ``≥ W_M + W_S − 2E₀ ≥ −2E₀``. ``E₀``
(``initial_energy_j``, the ``E_store(0)`` of the paper's eq. 3, granted once) bridges the
first delay, before any energy from the other side can arrive. Each
passivity controller acts only when the tick's output would make its observer negative,
and then exactly enough for W = 0:

* master (impedance causality: velocity in, force out): variable damping
  ``F ← F + β·v_m`` with ``β = −W/(ΔT·|v_m|²)``, W the observer value the tick would
  leave. Guard: below ``min_speed_m_s`` that β is unbounded, so the force is scaled down
  instead, ``F ← F·W_prev/(−P·ΔT)``, which also leaves W = 0.
* slave (admittance causality: force in, velocity out): a series element that reduces
  the commanded velocity, ``v ← c·v``, c ∈ [0, 1]. The PD force
  ``F = kp(x_d − x_s) + kd(v − ẋ_s)`` depends on v, so instead of the textbook
  ``β = −W/(ΔT·|F|²)`` with a stale F, the port power ``P(c) = −c·v·F₀ − kd·c²|v|²``
  (``F₀`` = the PD force at zero velocity) is solved for ``P(c)·ΔT = −W_prev``: the
  largest root of a quadratic. c = 0 always satisfies it (no motion, no output).

After either controller the observer is never below zero (saturation of the force is
applied *before* the check, and a final check falls back to zero output).

Drift: the slave's commanded position integrates the velocity the controller let
through, so whatever it removed becomes a position offset from the master. Artigas et
al. feed the offset back *before* the passivity controller, so it is corrected only
with energy the channel has: ``v = ẋ_m(t − T) + k_drift·(x_m(t − T) − x_d)``.
"""

from __future__ import annotations

import math

from wavetele.common.control import MasterCoupler, SlaveCoupler
from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario
from wavetele.common.schemes import register
from wavetele.common.waves import Impedance, Vec, clip_norm, dot, zeros

__all__ = ["PassivityObserver", "TdpaMaster", "TdpaSlave"]


class PassivityObserver:
    """``W = E₀ + E_in^remote(t − T) − E_out^local``: the energy this port may still take out."""

    __slots__ = ("dt", "e0", "e_out", "remote", "remote_base")

    def __init__(self, dt: float, e0: float):
        self.dt = dt
        self.e0 = e0  # E_store(0) of eq. 3: the channel may start with this much energy
        self.e_out = 0.0  # energy this port took out of the channel
        self.remote = 0.0  # remote input energy credited so far (as last received)
        self.remote_base: float | None = None

    def rebase(self, rx: ReceivePort) -> None:
        """A new sender incarnation: count its energy from now on, keeping what was credited.

        W stays continuous: the new counter starts where the old left off, so a restart
        grants no second E₀, and energy sent while we were not listening is not credited.
        """
        self.remote_base = None if rx.held is None else rx.held.e_in - self.remote

    def available(self, rx: ReceivePort) -> float:
        """W before this tick's output (never negative while the controller acts)."""
        held = rx.held
        if held is not None:
            if self.remote_base is None:
                self.rebase(rx)
            self.remote = held.e_in - self.remote_base
        return self.e0 + self.remote - self.e_out

    def commit(self, power_in: float) -> None:
        if power_in < 0.0:
            self.e_out -= power_in * self.dt


_ROUNDING_J = 1e-12  # an exact controller step may leave W at −1e-17: not a reason to cut the output


def _scaled_to(f: Vec, p: float, budget: float, dt: float) -> Vec:
    """``f`` scaled so that an output power ``p < 0`` takes out at most ``budget`` this tick."""
    return f * (max(0.0, budget) / (-p * dt))


class TdpaMaster(MasterCoupler):
    """The spring ``F = K(x_m − x_s(t − T))`` with the impedance-type passivity controller; sends ẋ_m."""

    def __init__(self, sc: Scenario):
        self.k = sc.control.schemes.tdpa.kp_n_m
        self.dt = sc.dt
        self.force_limit = sc.master.force_limit_n
        self.v2_min = sc.control.schemes.tdpa.min_speed_m_s**2
        self.observer = PassivityObserver(sc.dt, sc.control.schemes.tdpa.initial_energy_j)
        self.w_used = zeros(sc.run.dof)
        self.beta = 0.0  # damping the controller added this tick (N·s/m)

    def rebase(self, rx: ReceivePort) -> None:
        self.observer.rebase(rx)

    def step(self, x_m: Vec, v_m: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec]:
        self.w_used = rx.w
        dt = self.dt
        f = clip_norm(self.k * (x_m - rx.W), self.force_limit)
        w_prev = self.observer.available(rx)
        p = dot(v_m, f)
        self.beta = 0.0
        if p < 0.0 and w_prev + p * dt < 0.0:
            v2 = dot(v_m, v_m)
            if v2 >= self.v2_min:
                self.beta = -(w_prev + p * dt) / (dt * v2)  # β = −W/(ΔT·|v|²)
                f = clip_norm(f + self.beta * v_m, self.force_limit)
            else:
                f = _scaled_to(f, p, w_prev, dt)
            p = dot(v_m, f)
            if p < 0.0 and w_prev + p * dt < -_ROUNDING_J:  # saturation undid part of the damping
                f = _scaled_to(f, p, w_prev, dt)
                p = dot(v_m, f)
        self.power_in = p
        self.observer.commit(p)
        return f, v_m


class TdpaSlave(SlaveCoupler):
    """PD tracking of the passivated, drift-compensated velocity command; sends ẋ_s (its integral is x_s)."""

    def __init__(self, sc: Scenario):
        s, p = sc.slave, sc.control.schemes.tdpa
        self.kp, self.kd = s.kp_n_m, s.kd_ns_m
        self.force_limit, self.velocity_limit = s.force_limit_n, s.velocity_limit_m_s
        self.drift_gain = p.drift_gain_1_s
        self.dt = sc.dt
        self.observer = PassivityObserver(sc.dt, sc.control.schemes.tdpa.initial_energy_j)
        self.w_used = zeros(sc.run.dof)
        self.x_d = zeros(sc.run.dof)
        self.scale = 1.0  # c: share of the commanded velocity the controller let through

    def rebase(self, rx: ReceivePort) -> None:
        self.observer.rebase(rx)

    def _largest_scale(self, v: Vec, f0: Vec, budget: float) -> float:
        """Largest c ∈ [0, 1] with ``(c·v·F₀ + kd·c²|v|²)·ΔT ≤ budget`` (output at most the budget)."""
        a = self.kd * dot(v, v)
        b = dot(v, f0)
        e = max(0.0, budget) / self.dt
        if a <= 1e-12:  # no kd: P is linear in c
            return min(1.0, e / b) if b > 0.0 else 1.0
        c = (-b + math.sqrt(b * b + 4.0 * a * e)) / (2.0 * a)
        return min(1.0, max(0.0, c))

    def step(self, x_s: Vec, v_s: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec, Vec]:
        self.w_used = rx.w
        dt = self.dt
        v = clip_norm(rx.w + self.drift_gain * (rx.W - self.x_d), self.velocity_limit)
        f0 = self.kp * (self.x_d - x_s) - self.kd * v_s
        w_prev = self.observer.available(rx)
        force = clip_norm(f0 + self.kd * v, self.force_limit)
        p = -dot(v, force)
        self.scale = 1.0
        if p < 0.0 and w_prev + p * dt < 0.0:
            self.scale = c = self._largest_scale(v, f0, w_prev)
            v = c * v
            force = clip_norm(f0 + self.kd * v, self.force_limit)
            p = -dot(v, force)
            if p < 0.0 and w_prev + p * dt < -_ROUNDING_J:  # saturation changed the force: stop commanding motion
                self.scale = 0.0
                v = 0.0 * v
                force = clip_norm(f0, self.force_limit)
                p = 0.0
        self.power_in = p
        self.observer.commit(p)
        self.x_d = self.x_d + v * dt
        return force, v_s, v


def _master(sc: Scenario, z: Impedance) -> TdpaMaster:
    return TdpaMaster(sc)


def _slave(sc: Scenario, z: Impedance) -> TdpaSlave:
    return TdpaSlave(sc)


register("tdpa", _master, _slave)
