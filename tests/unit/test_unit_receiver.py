"""ReceivePort: the gate in front, zero-order hold of the newest packet, estimator feeding, tick mapping."""

from __future__ import annotations

import numpy as np
import pytest
from wavetele.common.identification import CorrelationEstimator, IdentificationConfig
from wavetele.common.packets import SequenceGate, WavePacket
from wavetele.common.receiver import ReceivePort, project

DT = 0.001
DT_NS = 1_000_000


class _Recorder:
    """A DelayEstimator that records what the port feeds it."""

    def __init__(self):
        self.packets: list[tuple[int, float, float]] = []
        self.ticks: list[tuple[int, float]] = []

    def on_packet(self, k, value, delay_s):
        self.packets.append((k, value, delay_s))

    def on_tick(self, j, held):
        self.ticks.append((j, held))

    def estimate(self):  # pragma: no cover - not used
        raise NotImplementedError


def pkt(seq: int, *, tick: int | None = None, send_ns: int | None = None, w=None, W=None, inc: int = 1) -> WavePacket:
    tick = seq if tick is None else tick
    return WavePacket(
        "s",
        0,
        inc,
        seq,
        tick,
        tick * DT_NS if send_ns is None else send_ns,
        float(seq) if w is None else w,
        0.0 if W is None else W,
    )


def test_zero_order_hold_of_newest_and_late_packets_only_feed_the_estimator():
    rec = _Recorder()
    port = ReceivePort(1, DT, rec, SequenceGate())
    assert port.w == 0.0 and port.held is None
    assert port.receive(pkt(5), 10 * DT_NS) == "newest"
    port.end_tick(10)
    assert port.receive(pkt(3), 11 * DT_NS) == "late"  # older: estimator yes, hold no
    assert port.w == 5.0
    assert port.receive(pkt(5), 11 * DT_NS) == "duplicate"
    port.end_tick(11)
    port.end_tick(12)  # nothing arrives: the held value stands
    assert [k for k, _, _ in rec.packets] == [5, 3]
    assert rec.ticks == [(10, 5.0), (11, 5.0), (12, 5.0)]
    assert port.age_ticks(12) == 1
    assert port.delay_s == pytest.approx(5e-3)


def test_age_before_first_packet_is_large():
    port = ReceivePort(1, DT, None, SequenceGate())
    assert port.age_ticks(0) > 10**6


def test_new_sender_flag_is_set_for_one_tick_per_incarnation():
    port = ReceivePort(1, DT, None, SequenceGate())
    port.receive(pkt(0), 0)
    assert port.new_sender
    port.end_tick(0)
    assert not port.new_sender
    port.receive(pkt(1), DT_NS)
    assert not port.new_sender
    port.end_tick(1)
    assert port.receive(pkt(0, send_ns=10 * DT_NS, inc=2), 11 * DT_NS) == "unconfirmed"  # the peer restarted…
    assert not port.new_sender
    port.receive(pkt(1, send_ns=11 * DT_NS, inc=2), 12 * DT_NS)  # …and a second packet confirms it
    assert port.new_sender


def test_sender_ticks_are_mapped_onto_receiver_axis_through_clock_offset():
    """A sender whose tick 0 is 5 ms after ours, on a clock 1 s ahead of ours."""
    rec = _Recorder()
    t0 = 3_000_000_000
    port = ReceivePort(1, DT, rec, SequenceGate(), t0_ns=t0)
    offset = 1_000_000_000  # sender clock − our clock
    port.set_clock_offset(offset)
    sender_t0_ours = t0 + 5 * DT_NS
    for k in range(3):
        send = sender_t0_ours + k * DT_NS + offset
        rx = sender_t0_ours + k * DT_NS + 40 * DT_NS  # 40 ms one-way
        port.receive(pkt(k, send_ns=send), rx)
    assert port.tick_offset == 5
    assert [k for k, _, _ in rec.packets] == [5, 6, 7]
    assert all(d == pytest.approx(0.040) for _, _, d in rec.packets)
    assert port.delay_s == pytest.approx(0.040)


def test_tick_mapping_is_not_skewed_by_a_late_first_packet():
    """BUG: the tick offset comes from the first packet of an incarnation alone,
    round((send_ns − tick·Δt − t0)/Δt). A sender loop that ran 0.7 tick late on that one packet
    (GIL or VM stall) shifts every mapped sender tick by one for the whole incarnation: the
    correlator's delay is one tick off, and at decimation 1 with a sub-tick LAN delay every packet
    then looks "from the future" and is ignored. Lateness is one-sided, so the mapping should
    follow the earliest send_ns − tick·Δt seen (re-mapping when it decreases)."""
    rec = _Recorder()
    port = ReceivePort(1, DT, rec, SequenceGate())
    port.receive(pkt(0, send_ns=700_000), 1 * DT_NS)  # tick 0, sent 0.7 ms late
    for k in range(1, 20):
        port.receive(pkt(k), (k + 1) * DT_NS)  # on time from now on
    assert [k for k, _, _ in rec.packets[-5:]] == list(range(15, 20))
    assert port.tick_offset == 0


def test_clock_offset_learned_later_remaps_ticks():
    rec = _Recorder()
    port = ReceivePort(1, DT, rec, SequenceGate())
    offset = 7 * DT_NS
    port.receive(pkt(0, send_ns=offset), 2 * DT_NS)
    assert port.tick_offset == 7  # before the offset is known: sender clock taken as ours
    port.set_clock_offset(offset)
    assert port.tick_offset == 0
    port.receive(pkt(1, send_ns=offset + DT_NS), 3 * DT_NS)
    assert rec.packets[-1][0] == 1
    assert rec.packets[-1][2] == pytest.approx(2e-3)


def test_vector_waves_reach_the_estimator_as_joint_vectors():
    """Not their sum: two joints in antiphase would cancel in it (issue 18, point 1)."""
    rec = _Recorder()
    port = ReceivePort(3, DT, rec, SequenceGate())
    w = np.array([1.0, -1.0, 0.5])
    port.receive(pkt(0, w=w, W=np.zeros(3)), 0)
    port.end_tick(0)
    np.testing.assert_array_equal(rec.packets[0][1], w)
    np.testing.assert_array_equal(rec.ticks[0][1], w)
    one = _Recorder()
    port1 = ReceivePort(1, DT, one, SequenceGate())
    port1.receive(pkt(0, w=2.5), 0)
    port1.end_tick(0)
    assert type(one.packets[0][1]) is float and type(one.ticks[0][1]) is float  # 1 DOF stays on floats
    assert project(np.array([1.0, 2.0])) == 3.0 and project(4.0) == 4.0


def _sums_are_consistent(est: CorrelationEstimator) -> float:
    """max |R − Σ x1·x2| over lags, recomputed from the estimator's own buffers."""
    j, n = est.j, est.window
    x2 = est.buf.slice2(j - n + 1, n)
    direct = np.array([np.dot(est.buf.slice1(j - n + 1 - (est.lag_max - q), n), x2) for q in range(est.n_lags)])
    return float(np.max(np.abs(direct - est.raw()))), float(np.max(np.abs(direct)))


def test_remap_after_clock_offset_update_keeps_correlation_sums_exact(noise):
    """BUG: when a clock-offset update moves ``tick_offset`` back by one tick, the next packet maps
    onto the slot of the previous one. ``CorrelationEstimator.on_packet`` adds the new value's pairs
    without removing the old value's, so R keeps a residual forever (it is only ever updated
    incrementally): every later ρ is biased. The running sums must always equal eq. 18 over the
    buffers they are built from."""
    cfg = IdentificationConfig(decimation=1, window_s=0.2, lag_max_s=0.1, update_every=5)
    est = CorrelationEstimator(cfg, DT)
    port = ReceivePort(1, DT, est, SequenceGate())
    x = noise(3000, 0)
    delay = 30
    for j in range(3000):
        k = j - delay
        if k >= 0:
            port.receive(pkt(k, w=float(x[k])), j * DT_NS)
        if j == 1000:
            port.set_clock_offset(600_000)  # the synchronisation learns the sender clock is 0.6 ms ahead
        port.end_tick(j)
    err, scale = _sums_are_consistent(est)
    assert err <= 1e-9 * scale


def test_rewriting_a_sent_sample_keeps_sums_exact(noise):
    """Same defect, at the estimator: a second value for a sender tick (remap, or a restarted sender
    whose ticks map onto the old one's) must replace the first in R, not add to it."""
    cfg = IdentificationConfig(decimation=1, window_s=0.05, lag_max_s=0.03, update_every=5)
    est = CorrelationEstimator(cfg, DT)
    x = noise(400, 1)
    for j in range(400):
        if j >= 10:
            est.on_packet(j - 10, float(x[j - 10]), 0.01)
        if j == 300:
            est.on_packet(j - 12, 5.0, 0.012)  # tick 288 again, another value
        est.on_tick(j, float(x[j - 10]) if j >= 10 else 0.0)
    err, scale = _sums_are_consistent(est)
    assert err <= 1e-9 * scale
