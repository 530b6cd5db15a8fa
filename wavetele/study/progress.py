"""The study's progress bar on stderr: runs done of total, failed, rate and ETA.

On a terminal it is redrawn in place (at most ten times a second) and messages (a failed
run's traceback) are printed above it; elsewhere (CI logs, a file) a line is written at each
tenth of the runs and at least every ``LOG_EVERY_S`` seconds, so a log shows that a long
study moves.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["RunProgress", "eta_text"]

LOG_EVERY_S = 30.0
BAR = 30


def eta_text(seconds: float | None) -> str:
    """``1:02:03`` / ``2:03``, or ``?`` before the first run has finished."""
    if seconds is None:
        return "?"
    s = round(seconds)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class RunProgress:
    """Counts, rate and ETA of the runs being simulated (the stored ones are counted apart)."""

    def __init__(self, label: str = "study", *, enabled: bool = True, stream: TextIO | None = None, clock=time.monotonic):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self.clock = clock
        self.total = self.reused = self.simulated = self.failed = 0
        self.t0 = clock()
        self._last_draw = -1.0
        self._last_tenth = -1

    def start(self, total: int, reused: int) -> None:
        """``total`` runs to simulate, ``reused`` found stored."""
        self.total, self.reused, self.t0 = total, reused, self.clock()
        self._draw(force=True)

    def update(self, simulated: int, failed: int) -> None:
        self.simulated, self.failed = simulated, failed
        self._draw()

    def log(self, message: str) -> None:
        """A message above the bar (a failed run's scenario and traceback)."""
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(message.rstrip() + "\n")
        self._draw(force=True)

    def line(self) -> str:
        """``study [#####     ] 12/40 runs, 1 failed, 0.85 runs/s, ETA 0:33 (3 stored)``"""
        if not self.total:
            return f"{self.label}: nothing to simulate ({self.reused} stored)"
        done = self.simulated + self.failed
        elapsed = self.clock() - self.t0
        rate = done / elapsed if done and elapsed > 0 else None
        eta = (self.total - done) / rate if rate else None
        bar = "#" * (BAR * done // self.total)
        parts = [f"{self.label} [{bar:<{BAR}}] {done}/{self.total} runs"]
        if self.failed:
            parts.append(f"{self.failed} failed")
        parts.append(f"{rate:.2f} runs/s" if rate else "– runs/s")
        parts.append(f"ETA {eta_text(eta)}" if done < self.total else f"{eta_text(elapsed)} elapsed")
        return ", ".join(parts) + (f" ({self.reused} stored)" if self.reused else "")

    def _draw(self, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = self.clock()
        done = self.simulated + self.failed
        if self.tty:
            if force or done == self.total or now - self._last_draw >= 0.1:
                self._last_draw = now
                self.stream.write(f"\r{self.line()}\033[K")
                self.stream.flush()
            return
        tenth = 10 * done // self.total if self.total else 10
        if force or tenth > self._last_tenth or now - self._last_draw >= LOG_EVERY_S:
            self._last_tenth, self._last_draw = max(tenth, self._last_tenth), now
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def done(self) -> None:
        if self.enabled and self.tty:
            self.stream.write(f"\r{self.line()}\033[K\n")
            self.stream.flush()
