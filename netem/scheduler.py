"""The release scheduler: one heap of due times, served by one thread that sleeps to each due time.

The thread sleeps to an absolute deadline on CLOCK_MONOTONIC (``clock_nanosleep``, timer slack
cut from 50 µs to 1 ns): the earliest due time, or the next poll. It used to spin the last
300 µs before each release, which on two cores cost about half a core and starved the recorder
and Zenoh's threads; ``spin_ns`` (default 0) keeps that available for a quiet host. Handing the
GIL back and forth with other busy threads cost milliseconds in our measurements, so this thread
also does the arrivals' work: between releases it calls ``poll()`` at least every ``poll_ns`` (which
its owner may change at any time),
and the proxy's ``poll`` takes packets from Zenoh's own queues (no Python callback threads).

Clock: ``time.monotonic_ns()`` shifted once, at start, onto ``time.time_ns()``. It reads as
wall-clock nanoseconds (comparable with the senders' ``time.time_ns()`` stamps and with
``--epoch-ns``) but a later step of the system clock (NTP, manual) cannot make a packet leave
early or hang for the size of the step.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

from wavetele.kit.pacing import SystemClock, cut_timer_slack, sleep_until_monotonic
from wavetele.kit.realtime import make_realtime

__all__ = ["ReleaseScheduler", "WallClock"]

T = TypeVar("T")

_FOREVER = 2**63 - 1


class WallClock(SystemClock):
    """Monotonic nanoseconds on the wall-clock scale (``time.time_ns()`` at start): ``now_ns`` is ``pace_ns``."""

    def __init__(self) -> None:
        super().__init__()
        self.offset_ns = self._shift
        self.now_ns: Callable[[], int] = self.pace_ns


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

    def __init__(
        self,
        release: Callable[[list[T]], None],
        now_ns: Callable[[], int],
        *,
        poll: Callable[[int], bool] = _no_poll,
        spin_ns: int = 0,
        poll_ns: int = 500_000,
        rt_priority: int = 0,
        sleep_until: Callable[[int], None] | None = None,
    ):
        self._release = release
        self._now = now_ns
        # an absolute sleep on the scale of ``now_ns``; by default ``now_ns`` is monotonic time shifted by a constant
        self._sleep_until = sleep_until or self._shifted_sleep(now_ns)
        self._poll = poll
        self._spin_ns = spin_ns
        self.poll_ns = poll_ns  # read every round: the owner may adapt it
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

    @staticmethod
    def _shifted_sleep(now_ns: Callable[[], int]) -> Callable[[int], None]:
        shift = now_ns() - time.monotonic_ns()
        return lambda deadline_ns: sleep_until_monotonic(deadline_ns - shift)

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
        cut_timer_slack()
        if self._rt_priority:
            self.rt_error = make_realtime(self._rt_priority)
        self._started.set()
        heap, lock, now, spin, poll = self._heap, self._lock, self._now, self._spin_ns, self._poll
        stopping = False
        while True:
            t = now()
            if heap and heap[0][0] - t <= spin:
                while now() < heap[0][0]:  # only this thread pops: the top can only get earlier (spin_ns > 0 only)
                    pass
                batch = []
                with lock:
                    t = now()
                    while heap and heap[0][0] <= t:
                        batch.append(heapq.heappop(heap)[2])
                self._release(batch)
                continue
            poll_ns = self.poll_ns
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
            self._sleep_until(min(deadline, t + poll_ns))
