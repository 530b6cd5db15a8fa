"""A paced outbox: messages go out in order at a bounded rate, none dropped.

netem's truth stream (one record per packet, for the recorder alone) comes in bursts: a
hold-and-flush blackout releases 3 s of packets at once, 6 000 wave packets and 6 000 truth
records within milliseconds, more than the transmit queue of a link to a recorder that is
slow for a moment holds, so DROP lost truth records (a fresh-clone test run: 3 648 of > 5 900). Each record
carries its own times, so sending it a little later changes nothing; a token bucket spreads a
burst over a second or two while the wave packets themselves still leave at once.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

__all__ = ["PacedOutbox"]


class PacedOutbox:
    """At most ``rate_per_s`` messages a second through ``put``, bursts of ``burst``; ``send_due`` when there is time."""

    def __init__(self, put: Callable[[bytes], object], now_ns: Callable[[], int], *, rate_per_s: float, burst: int):
        if rate_per_s <= 0 or burst < 1:
            raise ValueError(f"rate_per_s must be positive and burst at least 1 (got {rate_per_s}, {burst})")
        self._put, self._now = put, now_ns
        self._per_ns = rate_per_s / 1e9
        self._burst = float(burst)
        self._tokens = float(burst)
        self._t_ns = now_ns()
        self._queue: deque[bytes] = deque()
        self.high_water = 0

    def __len__(self) -> int:
        return len(self._queue)

    def append(self, data: bytes) -> None:
        """Queue one message (any thread); it leaves at the next ``send_due`` the bucket allows."""
        q = self._queue
        q.append(data)
        if len(q) > self.high_water:
            self.high_water = len(q)

    def send_due(self) -> None:
        """Send what the bucket allows now (the sending thread only)."""
        q = self._queue
        if not q:
            return
        now = self._now()
        tokens = min(self._burst, self._tokens + (now - self._t_ns) * self._per_ns)
        self._t_ns = now
        put = self._put
        while q and tokens >= 1.0:
            put(q.popleft())
            tokens -= 1.0
        self._tokens = tokens

    def flush(self, timeout_s: float, sleep: Callable[[float], object] = time.sleep) -> None:
        """Everything still queued, at the rate while ``timeout_s`` lasts, then the rest at once
        (at the end, before the session closes: all at once is the burst this is here to avoid)."""
        deadline = self._now() + timeout_s * 1e9
        while self._queue and self._now() < deadline:
            self.send_due()
            sleep(0.001)
        q, put = self._queue, self._put
        while q:
            put(q.popleft())
