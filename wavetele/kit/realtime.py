"""Real-time scheduling for a loop thread and the Zenoh threads it hands its packets to.

On a shared 2-core machine a CPU-bound neighbour starves a 1 kHz Python loop (measured: half
the ticks late, p99 lateness ~100 ms); with SCHED_FIFO the loop preempts it. On Linux the
policy is per thread, and a new thread inherits its creator's: :func:`make_io_realtime` before
Zenoh starts puts Zenoh's threads one level below the loop, :func:`make_realtime` in the loop
thread lifts that thread alone. Zenoh's threads must not stay at normal scheduling: while
real-time loops were busy (a 6 000-packet hold flush) they could not send what the loops
published, their queues filled, and DROP lost a fifth of a burst on its way to the recorder
(measured in 4 of 9 emulated bursts; none in 9 with them at SCHED_FIFO one below).
"""

from __future__ import annotations

import os

__all__ = ["make_io_realtime", "make_realtime"]


def make_realtime(priority: int) -> str:
    """Switch the calling thread to SCHED_FIFO at ``priority``; returns '' on success, else why not."""
    if priority <= 0:
        return "not requested"
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, os.sched_get_priority_max(os.SCHED_FIFO))))
    except PermissionError:
        return "refused: needs root or CAP_SYS_NICE"
    except OSError as exc:
        return f"refused: {exc.strerror}"
    return ""


def make_io_realtime(loop_priority: int) -> str:
    """Before opening Zenoh: the calling thread, and so every thread it starts, one level below the loop."""
    return make_realtime(max(1, loop_priority - 1)) if loop_priority > 0 else "not requested"
