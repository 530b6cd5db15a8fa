"""Fixed-rate loop pacing by absolute deadlines on CLOCK_MONOTONIC: sleep to each deadline, no busy-wait.

Tick k is due at t0 + k·period, so lateness never accumulates. The loop thread sleeps with
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` (its timer slack cut from 50 µs to 1 ns), so
neither a wall-clock step nor the time between reading the clock and going to sleep moves a
deadline. Spinning bought little on this machine's host, which preempts the guest anyway (NOTES:
a 200 µs spin cost 13 % of a core for the same p99), and on two cores a spinning loop starves the
recorder and Zenoh's threads; ``spin_ns`` stays available (default 0) for quiet hosts. A tick that
starts after its deadline runs at once; ticks are skipped only when the loop falls more than
``max_behind`` ticks behind (a stalled VM), and that is counted.

Time scales: ``t0`` and the ``now`` handed to the body are on the wall-clock scale (the shared
start time and the send stamps are wall-clock), read as monotonic time shifted onto the wall
clock once, when the clock is made.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from wavetele.common.histogram import Histogram

__all__ = ["Clock", "Pacer", "PacerStats", "SystemClock", "cut_timer_slack", "sleep_until_monotonic"]

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc_nanosleep() -> Callable[[int], None] | None:
    """An absolute sleep on CLOCK_MONOTONIC through libc (ctypes releases the GIL while it sleeps)."""
    if not hasattr(os, "sched_getaffinity"):  # not Linux
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    ts = _Timespec()
    ref = ctypes.byref(ts)

    def sleep_until(deadline_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        fn(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ref, None)  # EINTR: the caller reads the clock and decides

    return sleep_until


def _relative_sleep(deadline_ns: int) -> None:
    left = deadline_ns - time.monotonic_ns()
    if left > 0:
        time.sleep(left * 1e-9)


sleep_until_monotonic: Callable[[int], None] = _libc_nanosleep() or _relative_sleep


def cut_timer_slack() -> None:
    """Ask Linux to wake this thread within 1 ns of its deadline instead of the default 50 µs."""
    with contextlib.suppress(OSError, AttributeError):  # not Linux: the default slack only costs precision
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)


def _wall_minus_monotonic() -> int:
    """``time_ns() − monotonic_ns()`` from the tightest of a few readings."""
    best: tuple[int, int] | None = None
    for _ in range(9):
        a = time.monotonic_ns()
        w = time.time_ns()
        b = time.monotonic_ns()
        if best is None or b - a < best[0]:
            best = (b - a, w - (a + b) // 2)
    assert best is not None
    return best[1]


class Clock:
    """Two readings of one clock: ``now_ns`` for stamps, ``pace_ns``/``sleep_until`` for deadlines."""

    def now_ns(self) -> int:
        raise NotImplementedError

    def pace_ns(self) -> int:
        """The pacing clock, on the same scale as ``now_ns`` but immune to clock steps."""
        return self.now_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        raise NotImplementedError


class SystemClock(Clock):
    """Wall-clock stamps (optionally shifted, to test clock-offset estimation); monotonic deadlines."""

    def __init__(self, offset_ns: int = 0):
        self.offset_ns = offset_ns
        self._shift = _wall_minus_monotonic() + offset_ns  # monotonic → this clock's wall scale

    def now_ns(self) -> int:
        return time.time_ns() + self.offset_ns

    def pace_ns(self) -> int:
        return time.monotonic_ns() + self._shift

    def sleep_until(self, deadline_ns: int) -> None:
        sleep_until_monotonic(deadline_ns - self._shift)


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
            "lateness_us_p999": lat["p999"],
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
        spin_ns: int = 0,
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
        """Sleep (then spin for ``spin_ns``, if set) until ``deadline_ns``; returns the time it returned at."""
        clock = self.clock
        now = clock.pace_ns()
        if deadline_ns - now > self.spin_ns:
            clock.sleep_until(deadline_ns - self.spin_ns)
            now = clock.pace_ns()
        while now < deadline_ns:
            if not self.spin_ns:  # woken early (a signal): sleep again
                clock.sleep_until(deadline_ns)
            now = clock.pace_ns()
        return now

    def run(
        self,
        t0_ns: int,
        body: Callable[[int, int], None],
        *,
        n_ticks: int | None = None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> None:
        cut_timer_slack()
        stats, period, pace = self.stats, self.period_ns, self.clock.pace_ns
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
            done = pace()
            stats.ticks += 1
            stats.late += late > self.late_threshold_ns
            stats.missed += late > period
            stats.lateness.add(late)
            stats.body.add(done - now)
            k += 1
