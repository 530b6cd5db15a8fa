"""The release scheduler: one heap of due times, served by one thread that sleeps, then spins.

Measured on this 2-core VM, a thread woken by a timer is 40–100 µs late at the median and
150–500 µs at p99, so no timer alone meets a 300 µs p99: the thread sleeps until ``spin_ns``
before the earliest due time (with the kernel's timer slack cut from 50 µs to 1 ns) and spins
on the clock for the rest. A spinning Python thread holds the GIL, and handing the GIL back
and forth with other busy threads cost milliseconds in our measurements, so this thread also
does the arrivals' work: between releases it calls ``poll()`` at least every ``poll_ns``, and
the proxy's ``poll`` takes packets from Zenoh's own queues (no Python callback threads).

Clock: ``time.monotonic_ns()`` shifted once, at start, onto ``time.time_ns()``. It reads as
wall-clock nanoseconds (comparable with the senders' ``time.time_ns()`` stamps and with
``--epoch-ns``) but a later step of the system clock (NTP, manual) cannot make a packet leave
early or hang for the size of the step.
"""

from __future__ import annotations

import contextlib
import ctypes
import heapq
import itertools
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

from wavetele.kit.realtime import make_realtime

__all__ = ["ReleaseScheduler", "WallClock"]

T = TypeVar("T")

_PR_SET_TIMERSLACK = 29
_FOREVER = 2**63 - 1


class WallClock:
    """Monotonic nanoseconds on the wall-clock scale (``time.time_ns()`` at start)."""

    def __init__(self) -> None:
        # the offset from the tightest of a few (monotonic, wall, monotonic) readings
        best = None
        for _ in range(9):
            a = time.monotonic_ns()
            w = time.time_ns()
            b = time.monotonic_ns()
            if best is None or b - a < best[0]:
                best = (b - a, w - (a + b) // 2)
        offset = best[1]
        self.offset_ns = offset
        mono = time.monotonic_ns
        self.now_ns: Callable[[], int] = lambda: mono() + offset


def _cut_timer_slack() -> None:
    """Ask Linux to wake this thread within 1 ns of its timeout instead of the default 50 µs."""
    with contextlib.suppress(OSError, AttributeError):  # not Linux: the default slack only costs precision
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)


def _no_poll(deadline_ns: int) -> bool:
    return False


class ReleaseScheduler(Generic[T]):
    """Items released in due order, each batch handed to ``release(batch)`` on the release thread.

    ``release`` receives every item due by now, in due order (ties in push order), and should
    only hand them on: the next due time waits for it. Everything else is done in
    ``poll(deadline_ns)``, called on the same thread when no release is due within ``spin_ns``
    and at least every ``poll_ns``; it must return by ``deadline_ns`` (the start of the next
    spin), True if it left work undone. ``push`` may be called from ``poll`` or any thread.
    """

    def __init__(self, release: Callable[[list[T]], None], now_ns: Callable[[], int], *, poll: Callable[[int], bool] = _no_poll,
                 spin_ns: int = 200_000, poll_ns: int = 200_000, rt_priority: int = 0):  # fmt: skip
        self._release = release
        self._now = now_ns
        self._poll = poll
        self._spin_ns = spin_ns
        self._poll_ns = poll_ns
        self._rt_priority = rt_priority
        self.rt_error = ""  # why SCHED_FIFO was refused, if it was
        self._heap: list[tuple[int, int, T]] = []
        self._order = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._started = threading.Event()
        self._drain = False
        self._left: list[T] = []
        self.failure: BaseException | None = None  # what stopped the thread, if it was not stop()
        self._thread = threading.Thread(target=self._main, name="netem-release", daemon=True)

    def start(self) -> None:
        """Start the thread; returns once its scheduling settings are applied (see ``rt_error``)."""
        self._thread.start()
        self._started.wait()

    def push(self, due_ns: int, item: T) -> None:
        with self._lock:
            heapq.heappush(self._heap, (due_ns, next(self._order), item))

    def __len__(self) -> int:
        return len(self._heap)

    def stop(self, *, drain: bool = False) -> list[T]:
        """Poll until nothing is left to do, then return the items not released; with
        ``drain``, first release every item at its due time."""
        self._drain = drain
        self._stop.set()
        self._thread.join()
        return self._left

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _main(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # kept for the owner, who reports it (see ``running``)
            self.failure = exc
            self._started.set()

    def _run(self) -> None:
        _cut_timer_slack()
        if self._rt_priority:
            self.rt_error = make_realtime(self._rt_priority)
        self._started.set()
        heap, lock, now, spin, poll_ns, poll = self._heap, self._lock, self._now, self._spin_ns, self._poll_ns, self._poll
        stopping = False
        while True:
            t = now()
            if heap and heap[0][0] - t <= spin:
                while now() < heap[0][0]:  # only this thread pops: the top can only get earlier
                    pass
                batch = []
                with lock:
                    t = now()
                    while heap and heap[0][0] <= t:
                        batch.append(heapq.heappop(heap)[2])
                self._release(batch)
                continue
            deadline = heap[0][0] - spin if heap else t + poll_ns
            if poll(deadline):
                continue
            if self._stop.is_set() and (not stopping or not heap):
                while poll(_FOREVER):  # what arrived before the stop, and the books of what left
                    pass
                if stopping or not self._drain:
                    with lock:
                        self._left = [entry[2] for entry in sorted(heap)]
                        heap.clear()
                    return
                stopping = True
                continue
            wake = min(deadline, now() + poll_ns)
            time.sleep(max(0, wake - now()) / 1e9)
