"""Logging that cannot flood: at most one record per reason per interval, with the count since.

Called from the station loops on every dropped packet: a counter per reason, and a ``logging``
warning (queued, never written by the caller: ``wavetele.kit.logs``) once per interval.
"""

from __future__ import annotations

import logging
import time

__all__ = ["RateLimitedLog"]


class RateLimitedLog:
    def __init__(self, logger: logging.Logger | str, interval_s: float = 1.0):
        self.log = logging.getLogger(logger) if isinstance(logger, str) else logger
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._pending: dict[str, int] = {}

    def event(self, reason: str, detail: str = "") -> None:
        now = time.monotonic()
        self._pending[reason] = self._pending.get(reason, 0) + 1
        if now - self._last.get(reason, -1e9) >= self.interval_s:
            n = self._pending.pop(reason)
            self._last[reason] = now
            self.log.warning("dropped %d packet(s): %s%s", n, reason, " — " + detail if detail else "")
