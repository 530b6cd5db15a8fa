"""Logging that cannot flood: at most one line per reason per interval, with the count since."""

from __future__ import annotations

import sys
import time

__all__ = ["RateLimitedLog"]


class RateLimitedLog:
    def __init__(self, name: str, interval_s: float = 1.0, stream=None):
        self.name = name
        self.interval_s = interval_s
        self.stream = stream or sys.stderr
        self._last: dict[str, float] = {}
        self._pending: dict[str, int] = {}

    def event(self, reason: str, detail: str = "") -> None:
        now = time.monotonic()
        self._pending[reason] = self._pending.get(reason, 0) + 1
        if now - self._last.get(reason, -1e9) >= self.interval_s:
            n = self._pending.pop(reason)
            self._last[reason] = now
            self.stream.write(f"{self.name}: dropped {n} packet(s): {reason}{' — ' + detail if detail else ''}\n")
            self.stream.flush()
