"""NTP-style clock offset between two processes, over a Zenoh query that bypasses netem.

The querier sends t1, the responder stamps t2 (receipt) and t3 (reply), the querier
stamps t4; offset θ = ((t2 − t1) + (t3 − t4))/2 (peer clock − ours), round trip
δ = (t4 − t1) − (t3 − t2). The estimate is the θ of the sample with the smallest δ among
the recent ones: its error is at most half that sample's path asymmetry.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import msgpack
import zenoh

from wavetele.kit.pacing import Clock

__all__ = ["ClockResponder", "ClockSync", "offset_and_rtt"]


def offset_and_rtt(t1: int, t2: int, t3: int, t4: int) -> tuple[int, int]:
    return ((t2 - t1) + (t3 - t4)) // 2, (t4 - t1) - (t3 - t2)


class ClockResponder:
    """Answers clock queries on ``key`` with (t1, t2, t3)."""

    def __init__(self, session: zenoh.Session, key: str, clock: Clock):
        self.clock = clock
        self.queryable = session.declare_queryable(key, self._reply)

    def _reply(self, query: zenoh.Query) -> None:
        t2 = self.clock.now_ns()
        try:
            t1 = int(msgpack.unpackb(query.payload.to_bytes())) if query.payload is not None else 0
        except Exception:  # a malformed query gets no answer
            return
        query.reply(query.key_expr, msgpack.packb([t1, t2, self.clock.now_ns()]))


@dataclass(frozen=True)
class ClockEstimate:
    offset_ns: int  # peer clock − our clock
    rtt_ns: int
    samples: int


class ClockSync:
    """Measures the peer's clock offset in a background thread: a burst at start, then periodically."""

    def __init__(
        self, session: zenoh.Session, peer_key: str, clock: Clock, *, interval_s: float = 1.0, burst: int = 8, keep: int = 32
    ):
        self.session = session
        self.key = peer_key
        self.clock = clock
        self.interval_s = interval_s
        self.burst = burst
        self.samples: deque[tuple[int, int]] = deque(maxlen=keep)
        self.estimate: ClockEstimate | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="clock-sync", daemon=True)

    def start(self) -> ClockSync:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def measure_once(self, timeout_s: float = 0.5) -> tuple[int, int] | None:
        t1 = self.clock.now_ns()
        for reply in self.session.get(self.key, payload=msgpack.packb(t1), timeout=timeout_s):
            t4 = self.clock.now_ns()
            if reply.ok is None:
                continue
            try:
                e1, t2, t3 = msgpack.unpackb(reply.ok.payload.to_bytes())
            except Exception:
                continue
            if e1 != t1:
                continue
            sample = offset_and_rtt(t1, t2, t3, t4)
            self.samples.append(sample)
            best = min(self.samples, key=lambda s: s[1])
            self.estimate = ClockEstimate(best[0], best[1], len(self.samples))
            return sample
        return None

    def _run(self) -> None:
        n = 0
        while not self._stop.is_set():
            self.measure_once()
            n += 1
            self._stop.wait(0.02 if n < self.burst or self.estimate is None else self.interval_s)
