"""An attacker inside a session: captures a genuine stream, then fires hostile packets at its receiver's key.

Every hostile packet is built from the newest captured genuine packet (see faults.hostile)
so it differs from a valid one only in what its class names. Replays use captured packets of
the right age: about half a second old (inside the receiver's 4096-packet window: *duplicate*)
or more than five seconds old (*stale*). Far-ahead packets take decreasing sequence numbers,
so no two of them ever confirm each other. Pacing is by absolute deadlines (like the stations').
"""

from __future__ import annotations

import itertools
import random
import threading
import time
from collections import Counter, deque
from collections.abc import Iterable

import msgpack
import zenoh
from faults.hostile import DECODE_CLASSES, GATE_CLASSES, forge, pack
from wavetele.common.packets import decode

__all__ = ["ALL_REASONS", "Capture", "inject"]

ALL_REASONS = (*DECODE_CLASSES, *GATE_CLASSES, "stale", "ahead")


class Capture:
    """Genuine packets heard on a key, with their arrival times (a bounded history).

    The attacker hears its own packets on the same key, so only the genuine stream is kept: valid
    packets of the first incarnation heard (captures start before the attack), each a little
    ahead of the last one kept (replays, and jumps further than 10 s at 1 kHz, are not).
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        *,
        sid: str,
        direction: int,
        dof: int = 1,
        keep_s: float = 8.0,
        rate_hz: float = 1000.0,
    ):
        self.lock = threading.Lock()
        self.history: deque[tuple[int, bytes]] = deque(maxlen=int(keep_s * rate_hz * 1.5))
        self._want = (sid, direction, dof)
        self._inc: int | None = None
        self._seq = -1
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        sid, direction, dof = self._want
        p = decode(data, session=sid, direction=direction, dof=dof).packet
        if p is None or (self._inc is not None and (p.incarnation != self._inc or not 0 < p.seq - self._seq <= 10_000)):
            return
        with self.lock:
            self._inc, self._seq = p.incarnation, p.seq
            self.history.append((time.monotonic_ns(), data))

    def newest(self) -> dict | None:
        with self.lock:
            data = self.history[-1][1] if self.history else None
        return None if data is None else msgpack.unpackb(data, raw=False)

    def aged(self, min_s: float, max_s: float) -> bytes | None:
        """A captured packet between ``min_s`` and ``max_s`` old."""
        now = time.monotonic_ns()
        with self.lock:
            for t, data in reversed(self.history):
                age = (now - t) / 1e9
                if age >= min_s:
                    return data if age <= max_s else None
        return None

    def close(self) -> None:
        self.sub.undeclare()


def inject(
    session: zenoh.Session,
    key: str,
    capture: Capture,
    *,
    seconds: float,
    rate_hz: float = 1000.0,
    reasons: Iterable[str] = ALL_REASONS,
    seed: int = 0,
    flush_key: str | None = None,
) -> Counter:
    """Publish hostile packets on ``key`` for ``seconds`` at ``rate_hz``, cycling through ``reasons``; returns what was sent.

    ``flush_key``: a queryable of the receiver's process. Closing a session drops what still waits in its transmit
    queue, and under load this session's threads (normal priority, beside real-time loops) fall hundreds of packets
    behind; a query on the same link, queued behind them, comes back only once they have left."""
    rng = random.Random(seed)
    pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    sent: Counter = Counter()
    ahead_offset = 10**12
    period_ns = round(1e9 / rate_hz)
    start = time.monotonic_ns()
    end = start + round(seconds * 1e9)
    try:
        for k, reason in enumerate(itertools.cycle(list(reasons))):
            deadline = start + k * period_ns
            if deadline >= end:
                break
            while (slack := deadline - time.monotonic_ns()) > 0:
                time.sleep(min(slack / 1e9, 0.0005))
            template = capture.newest()
            if template is None:
                continue
            if reason == "duplicate":
                data = capture.aged(0.3, 1.0)
            elif reason == "stale":
                data = capture.aged(5.5, 7.5)
            elif reason == "ahead":
                ahead_offset -= 1000  # each one behind the previous: never a consistent pair
                data = pack({**template, "seq": template["seq"] + ahead_offset, "tick": template["tick"] + ahead_offset})
            else:
                data = forge(reason, template, rng)
            if data is None:
                continue
            pub.put(data)
            sent[reason] += 1
    finally:
        if flush_key is not None:
            for _ in session.get(flush_key, payload=msgpack.packb(0), timeout=30.0):
                pass
        pub.undeclare()
    return sent
