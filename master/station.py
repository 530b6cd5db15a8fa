"""The master station: the operator's side of one control tick (operator model, master device,
master coupler, force fade on link loss). Pure step code like ``wavetele.common``: no Zenoh, no
files, no clocks; ``wavetele master`` and the lockstep simulator step the same object.
"""

from __future__ import annotations

from collections.abc import Sequence

from wavetele.common.control import MasterCoupler
from wavetele.common.packets import FLAG_FADING, M2S, WavePacket
from wavetele.common.plant import MassDamper, Operator
from wavetele.common.scenario import Scenario
from wavetele.common.schemes import make_master_coupler
from wavetele.common.station import MASTER_FIELDS, Station
from wavetele.common.waves import Vec, clip_norm, zeros

__all__ = ["MasterStation"]


class MasterStation(Station):
    """The operator's side: operator model, master device, master coupler, force fade on link loss."""

    __slots__ = ("_fade_step", "_force_limit", "f_fb", "f_op", "fade", "operator", "ref")
    direction_out = M2S
    fields = MASTER_FIELDS

    def __init__(self, sc: Scenario, *, session: str = "sim", incarnation: int = 1, t0_ns: int = 0):
        super().__init__(sc, "master", session=session, incarnation=incarnation, t0_ns=t0_ns)
        m = sc.master
        self.plant = MassDamper(m.mass_kg, m.damping_ns_m, self.dof)
        op = sc.operator
        self.operator = Operator(op.reference.build(), op.kp_n_m, op.kd_ns_m, op.force_limit_n, self.dof)
        self.coupler: MasterCoupler = make_master_coupler(sc, self.z)
        self.fade = 1.0
        self._fade_step = sc.dt / sc.safety.fade_s
        self._force_limit = sc.master.force_limit_n
        self.ref: Vec = zeros(self.dof)
        self.f_op: Vec = zeros(self.dof)
        self.f_fb: Vec = zeros(self.dof)

    def step(
        self,
        j: int,
        arrivals: Sequence[WavePacket],
        *,
        rx_ns: Sequence[int] | None = None,
        send_ns: int | None = None,
        peer_alive: bool = True,
    ) -> WavePacket:
        """One tick: receive, couple, move the device, meter energy; returns the packet to send."""
        self.j = j
        now = self.t0_ns + j * self.dt_ns
        self._receive(j, arrivals, rx_ns, now)
        if self._link_lost(j, peer_alive):
            fade = self.fade - self._fade_step
            self.fade = fade if fade > 0.0 else 0.0  # max(0, ·) without max(): its call costs 0.2 µs (3.11)
            self.flags = FLAG_FADING
        else:
            fade = self.fade + self._fade_step
            self.fade = fade if fade < 1.0 else 1.0
            self.flags = 0
        pl = self.plant
        f_fb, self.w_out = self.coupler.step(pl.x, pl.v, self.port, self.sigma)
        self.f_fb = f_fb = self.fade * clip_norm(f_fb, self._force_limit)
        self.ref, self.f_op = self.operator.act(j * self.dt, pl.x, pl.v)
        pl.step(self.f_op - f_fb, self.dt)
        self.energy.step(self.coupler.power_in, self.w_out, self.coupler.w_used)
        self.port.end_tick(j)
        return self._packet(j, now if send_ns is None else send_ns)

    def telemetry(self) -> tuple:
        return self._row(self.ref, self.f_op, self.f_fb, self.fade)
