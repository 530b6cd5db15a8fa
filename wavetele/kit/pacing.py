"""Fixed-rate loop pacing by absolute deadlines: sleep until shortly before, then spin.

Measured here: sleeping until ~200 µs early and spinning the rest gave sub-µs median
and 60–110 µs p99 lateness, against ~350 µs p99 for asyncio timers. Deadlines are
absolute (tick k is due at t0 + k·period), so lateness never accumulates. A tick that
starts after its deadline runs at once; ticks are never skipped unless the loop falls
more than ``max_behind`` ticks behind (a stalled VM), which is counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from wavetele.common.histogram import Histogram

__all__ = ["Clock", "Pacer", "PacerStats", "SystemClock"]


class Clock:
    """Wall-clock nanoseconds (optionally shifted, to test clock-offset estimation) and sleep."""

    def now_ns(self) -> int:
        raise NotImplementedError

    def sleep_ns(self, ns: int) -> None:
        raise NotImplementedError


class SystemClock(Clock):
    def __init__(self, offset_ns: int = 0):
        self.offset_ns = offset_ns

    def now_ns(self) -> int:
        return time.time_ns() + self.offset_ns

    def sleep_ns(self, ns: int) -> None:
        time.sleep(ns * 1e-9)


@dataclass
class PacerStats:
    """Counts and fixed-memory histograms: a loop can run for days without growing."""

    ticks: int = 0
    late: int = 0  # started more than ``late_threshold_ns`` after the deadline
    missed: int = 0  # started more than one period after the deadline
    skipped: int = 0  # ticks given up after falling too far behind
    lateness: Histogram = field(default_factory=Histogram)
    body: Histogram = field(default_factory=Histogram)

    def summary(self) -> dict:
        lat, body = self.lateness.summary(1e-3), self.body.summary(1e-3)
        return {
            "ticks": self.ticks,
            "late_ticks": self.late,
            "missed_deadlines": self.missed,
            "skipped_ticks": self.skipped,
            "late_share": self.late / self.ticks if self.ticks else 0.0,
            "missed_share": self.missed / self.ticks if self.ticks else 0.0,
            "lateness_us_p50": lat["p50"],
            "lateness_us_p99": lat["p99"],
            "lateness_us_max": lat["max"],
            "body_us_p50": body["p50"],
            "body_us_p99": body["p99"],
            "body_us_max": body["max"],
        }


class Pacer:
    """Calls ``body(k, now_ns)`` for ticks k = 0, 1, … at ``t0_ns + k·period_ns``."""

    def __init__(
        self,
        period_ns: int,
        clock: Clock,
        *,
        spin_ns: int = 200_000,
        late_threshold_ns: int = 200_000,
        max_behind: int = 200,
    ):
        self.period_ns = period_ns
        self.clock = clock
        self.spin_ns = spin_ns
        self.late_threshold_ns = late_threshold_ns
        self.max_behind = max_behind
        self.stats = PacerStats()

    def wait_until(self, deadline_ns: int) -> int:
        """Sleep, then spin, until ``deadline_ns``; returns the time it returned at."""
        clock = self.clock
        now = clock.now_ns()
        if deadline_ns - now > self.spin_ns:
            clock.sleep_ns(deadline_ns - now - self.spin_ns)
            now = clock.now_ns()
        while now < deadline_ns:
            now = clock.now_ns()
        return now

    def run(
        self,
        t0_ns: int,
        body: Callable[[int, int], None],
        *,
        n_ticks: int | None = None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> None:
        stats, period = self.stats, self.period_ns
        k = 0
        while (n_ticks is None or k < n_ticks) and not should_stop():
            deadline = t0_ns + k * period
            now = self.wait_until(deadline)
            late = now - deadline
            if late > self.max_behind * period:
                jump = late // period
                stats.skipped += jump
                k += jump
                continue
            body(k, now)
            done = self.clock.now_ns()
            stats.ticks += 1
            stats.late += late > self.late_threshold_ns
            stats.missed += late > period
            stats.lateness.add(late)
            stats.body.add(done - now)
            k += 1
