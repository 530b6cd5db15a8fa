"""A small progress line on stderr: redrawn in place on a terminal, every 10 % otherwise."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    def __init__(self, label: str, *, enabled: bool = True, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = self.enabled and self.stream.isatty()
        self.t0 = time.monotonic()
        self._last_decile = -1
        self._last_draw = 0.0

    def __call__(self, fraction: float, status: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if self.tty:
            if now - self._last_draw < 0.1 and fraction < 1.0:
                return
            self._last_draw = now
            bar = "#" * int(fraction * 30)
            self.stream.write(f"\r{self.label} [{bar:<30}] {fraction * 100:5.1f}% {now - self.t0:6.1f}s {status}\033[K")
            self.stream.flush()
        else:
            decile = int(fraction * 10)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label}: {decile * 10}% ({now - self.t0:.1f}s) {status}\n")
                self.stream.flush()

    def done(self, status: str = "") -> None:
        if not self.enabled:
            return
        if self.tty:
            self(1.0, status)
            self.stream.write("\n")
        else:
            self.stream.write(f"{self.label}: done in {time.monotonic() - self.t0:.1f}s {status}\n")
        self.stream.flush()
