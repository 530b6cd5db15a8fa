"""Hostile packets against the receive path (decode, then the sequence gate), as a station runs it.

tests/unit/test_unit_packets.py shows decode never raises and names *a* reason; here every
hostile class must be counted under *its own* reason while genuine traffic flows, replays and
out-of-window sequence numbers never get through the gate, and no genuine packet is lost to
an attacker's noise (a consistent forger who can publish is the security profile's job).
"""

from __future__ import annotations

import math
import random
from collections import Counter

import msgpack
import numpy as np
import pytest
from faults.hostile import DECODE_CLASSES, GATE_CLASSES, forge
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wavetele.common.packets import DROP_REASONS, M2S, SequenceGate, WavePacket, decode, encode

pytestmark = pytest.mark.timeout(120)
SESSION = "fault-sess"
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def genuine(seq: int, dof: int = 1, inc: int = 77, t0: int = 10**18) -> WavePacket:
    w = 0.01 * seq if dof == 1 else np.full(dof, 0.01 * seq)
    return WavePacket(SESSION, M2S, inc, seq, seq, t0 + seq * 1_000_000, w, w, 0.1, 0.2, 0.3, 0)


def as_map(p: WavePacket) -> dict:
    return msgpack.unpackb(encode(p), raw=False)


class Receiver:
    """The station loop's receive path: decode with drop reasons, then the gate (counts merged as the summary does)."""

    def __init__(self, dof: int):
        self.dof = dof
        self.gate = SequenceGate()
        self.drops: Counter = Counter()
        self.accepted: list[tuple[int, int]] = []

    def feed(self, data: bytes) -> str:
        r = decode(data, session=SESSION, direction=M2S, dof=self.dof)
        if r.packet is None:
            self.drops[r.reason] += 1
            return r.reason
        verdict = self.gate.admit(r.packet)
        if verdict in ("newest", "late"):
            self.accepted.append((r.packet.incarnation, r.packet.seq))
        return verdict

    def rejected(self) -> Counter:
        return self.drops + Counter({k: v for k, v in self.gate.counts.items() if k not in ("newest", "late")})


ALL_CLASSES = sorted([*DECODE_CLASSES, *GATE_CLASSES])


@SETTINGS
@given(
    dof=st.integers(1, 4),
    plan=st.lists(st.sampled_from(ALL_CLASSES), min_size=1, max_size=120),
    seed=st.integers(0, 2**32 - 1),
)
def test_interleaved_hostile_packets_are_each_counted_under_their_reason_and_the_stream_goes_on(dof, plan, seed):
    rng = random.Random(seed)
    rx = Receiver(dof)
    injected: Counter = Counter()
    seq = 0
    for reason in plan:
        # two genuine packets between hostile ones (the attacker is at most as fast as the sender)
        for _ in range(2):
            assert rx.feed(encode(genuine(seq, dof))) == "newest"
            seq += 1
        template = as_map(genuine(seq - 1, dof))
        got = rx.feed(forge(reason, template, rng))
        assert got == reason, f"{reason} counted as {got}"
        injected[reason] += 1
    assert rx.rejected() == injected
    assert rx.accepted == [(77, s) for s in range(seq)], "every genuine packet once, nothing else"


@SETTINGS
@given(
    n=st.integers(10, 400),
    replays=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 10**6)), min_size=1, max_size=60),
)
def test_replayed_and_out_of_window_sequence_numbers_never_get_through(n, replays):
    """Old packets of the current sender (any age) are *duplicate* while in the window, *stale* beyond it."""
    rx = Receiver(1)
    window = rx.gate.window
    for s in range(n):
        rx.feed(encode(genuine(s)))
    for where, _ in replays:
        s = where % n
        verdict = rx.feed(encode(genuine(s)))
        assert verdict == ("duplicate" if s > n - 1 - window else "stale")
    assert rx.accepted == [(77, s) for s in range(n)]


def test_out_of_window_after_a_long_run_is_stale_not_duplicate():
    rx = Receiver(1)
    for s in range(6000):
        rx.feed(encode(genuine(s)))
    newest = 5999
    assert rx.feed(encode(genuine(newest - rx.gate.window))) == "stale"
    assert rx.feed(encode(genuine(newest - rx.gate.window + 1))) == "duplicate"
    assert rx.feed(encode(genuine(0))) == "stale"


@SETTINGS
@given(gaps=st.lists(st.integers(3, 10**6), min_size=1, max_size=50))
def test_single_far_ahead_packets_never_move_the_window(gaps):
    """Each forged packet far ahead of the newest is *ahead*; none confirms another (each is behind the
    previous one, so no two are consistent), and genuine packets keep arriving as newest."""
    rx = Receiver(1)
    seq, forged_seq = 0, 10**12
    for gap in gaps:
        for _ in range(2):
            assert rx.feed(encode(genuine(seq))) == "newest"
            seq += 1
        forged_seq -= gap
        assert rx.feed(encode(genuine(forged_seq))) == "ahead"
    assert rx.rejected() == Counter({"ahead": len(gaps)})
    assert rx.accepted == [(77, s) for s in range(seq)]


def test_two_consistent_forged_packets_do_take_the_window_the_limit_the_security_profile_closes():
    """What the guards cannot do: a forger who can publish a *consistent* stream (increasing seq and send
    time) is indistinguishable from a sender after a blackout. Only keeping it off the key helps
    (docs/security.md: TLS and access control)."""
    rx = Receiver(1)
    for s in range(10):
        rx.feed(encode(genuine(s)))
    assert rx.feed(encode(genuine(100_000))) == "ahead"
    assert rx.feed(encode(genuine(100_001))) == "newest"
    assert rx.feed(encode(genuine(10))) == "stale"


@SETTINGS
@given(
    incs=st.lists(st.integers(0, 2**64 - 1).filter(lambda i: i != 77), min_size=1, max_size=40, unique=True),
    future_ns=st.integers(1, 10**12),
)
def test_forged_incarnations_neither_take_over_nor_block_a_real_restart(incs, future_ns):
    rx = Receiver(1)
    for s in range(50):
        rx.feed(encode(genuine(s)))
    for i, inc in enumerate(incs):
        p = genuine(i, inc=inc, t0=10**18 + 50_000_000 + future_ns)
        assert rx.feed(encode(p)) == "unconfirmed"
        assert rx.feed(encode(genuine(50 + i))) == "newest"
    # the genuine peer restarts: two consistent packets of its new incarnation take over
    restart_t0 = 10**18 + 10**13
    verdicts = [rx.feed(encode(genuine(s, inc=12345, t0=restart_t0))) for s in range(5)]
    assert verdicts == ["unconfirmed", "newest", "newest", "newest", "newest"]
    # and a replay of the old incarnation is refused from then on
    assert rx.feed(encode(genuine(10))) == "replayed"


hostile_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not -1e12 <= x <= 1e12),
    st.integers(-(2**63), 2**64 - 1).filter(lambda x: not -1e12 <= x <= 1e12),
)


@SETTINGS
@given(st.sampled_from(["w", "W"]), st.integers(1, 16), st.data())
def test_any_non_finite_or_huge_wave_component_is_refused_by_reason(key, dof, data):
    m = as_map(genuine(3, dof))
    values = list(m[key])
    i = data.draw(st.integers(0, dof - 1))
    bad = data.draw(hostile_values)
    values[i] = bad
    m[key] = values
    r = decode(msgpack.packb(m), session=SESSION, direction=M2S, dof=dof)
    assert r.packet is None
    assert r.reason == ("non-finite" if not math.isfinite(bad) else "out-of-range")


@SETTINGS
@given(st.text(max_size=80).filter(lambda s: s != SESSION))
def test_every_foreign_session_id_is_a_session_drop(sid):
    m = as_map(genuine(3))
    m["sid"] = sid
    r = decode(msgpack.packb(m), session=SESSION, direction=M2S, dof=1)
    # names longer than the decoder's string limit fail while parsing
    assert r.reason == ("session" if len(sid.encode()) <= 256 else "not-msgpack")


def test_every_reason_the_receiver_can_count_is_exercised():
    """The classes cover every drop reason of the codec and gate except ``stale``/``ahead``, which need
    the stream's position and have their own tests above."""
    covered = set(DECODE_CLASSES) | set(GATE_CLASSES) | {"stale", "ahead"}
    assert covered == set(DROP_REASONS)
