"""One incoming stream as a control loop sees it: gated, the newest packet held, delay identified."""

from __future__ import annotations

from wavetele.common.identification import DelayEstimator
from wavetele.common.packets import SequenceGate, WavePacket
from wavetele.common.waves import Vec, zeros

__all__ = ["ReceivePort", "project"]


def project(w: Vec) -> float:
    """The sum over DOFs of a wave vector (``⟨1, w⟩``: what a dither added to every joint meets).

    Not what the delay estimator correlates: antiphase joints cancel in the sum, so the
    estimator is fed the joint vector itself (see ``common/identification``)."""
    return w if isinstance(w, float) else float(w.sum())


class ReceivePort:
    """Holds the newest packet (zero-order hold between arrivals) and feeds the estimator.

    Sender ticks are mapped onto this receiver's tick axis with ``tick_offset``, derived
    from the sender incarnation's tick-0 time (send time minus tick·Δt, moved to our clock
    by ``clock_offset_ns`` = sender clock − our clock). A sender can only send late, never
    early, so the earliest such time seen is the truest; the mapping follows it.
    """

    def __init__(self, dof: int, dt: float, estimator: DelayEstimator | None, gate: SequenceGate, *, t0_ns: int = 0):
        self.dof = dof
        self.dt_ns = round(dt * 1e9)
        self.estimator = estimator
        self.gate = gate
        self.t0_ns = t0_ns
        self.clock_offset_ns = 0
        self.tick_offset = 0
        self.held: WavePacket | None = None
        self.w: Vec = zeros(dof)
        self.W: Vec = zeros(dof)
        self.delay_s = 0.0  # timestamp transit time of the held packet
        self.last_accept_j = -1
        self.new_sender = False  # the held packet is the first of a sender incarnation
        self._incarnation: int | None = None
        self._sender_t0: int | None = None  # earliest send_ns − tick·Δt of this incarnation (sender clock)
        self._j = 0

    def set_clock_offset(self, offset_ns: int) -> None:
        self.clock_offset_ns = offset_ns
        if self._sender_t0 is not None:
            self._map_ticks()

    def _map_ticks(self) -> None:
        self.tick_offset = round((self._sender_t0 - self.clock_offset_ns - self.t0_ns) / self.dt_ns)

    def receive(self, p: WavePacket, rx_ns: int) -> str:
        """Admit one decoded packet; returns the gate's verdict (a drop reason or newest/late)."""
        verdict = self.gate.admit(p)
        if verdict != "newest" and verdict != "late":
            return verdict
        if p.incarnation != self._incarnation:
            self._incarnation = p.incarnation
            self._sender_t0 = None
            self.new_sender = True
        sender_t0 = p.send_ns - p.tick * self.dt_ns
        if self._sender_t0 is None or sender_t0 < self._sender_t0:
            self._sender_t0 = sender_t0
            self._map_ticks()
        delay = (rx_ns - (p.send_ns - self.clock_offset_ns)) * 1e-9
        if self.estimator is not None:
            self.estimator.on_packet(p.tick + self.tick_offset, p.w, delay)
        self.last_accept_j = self._j
        if verdict == "newest":
            self.held = p
            self.w = p.w
            self.W = p.W
            self.delay_s = delay
        return verdict

    def end_tick(self, j: int) -> None:
        """Close receiver tick ``j``: the held value is what the loop used."""
        if self.estimator is not None:
            self.estimator.on_tick(j, self.w)
        self._j = j + 1
        self.new_sender = False

    def age_ticks(self, j: int) -> int:
        """Ticks since a packet was last accepted (a large number before the first)."""
        return j - self.last_accept_j if self.last_accept_j >= 0 else 1 << 30
