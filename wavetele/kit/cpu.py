"""CPU used by processes, read the same way for ours and for any other: ``/proc/PID/stat``.

A process's ``utime + stime`` there counts every thread (Zenoh's included); two readings give the
cores it used in between. The same reading works for a tree that reports nothing itself, which
is how ``wavetele bench --only stack`` compares an older tree with this one.
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Mapping

__all__ = ["STEADY_MARGIN_S", "CpuMeter", "cpu_seconds", "own_cpu_seconds", "proc_stat", "steady_window", "ticks_to_s"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


STEADY_MARGIN_S = 0.5  # left out at each end of a run's CPU window: start-up and shutdown are not the steady cost


def steady_window(start_ns: int, duration_s: float) -> tuple[int, int]:
    """Wall-clock ns of a run's steady part: tick 0 plus the margin to its end minus the margin (a tenth in short runs)."""
    margin = min(STEADY_MARGIN_S, duration_s / 10)
    return start_ns + round(margin * 1e9), start_ns + round((duration_s - margin) * 1e9)


def proc_stat(pid: int) -> tuple[str, list[bytes]] | None:
    """The command name and the fields after it of ``/proc/PID/stat`` (``fields[0]`` is the state), None if gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            text = f.read()
    except OSError:
        return None
    close = text.rindex(b")")  # the command name may hold spaces and parentheses
    return text[text.index(b"(") + 1 : close].decode(errors="replace"), text[close + 2 :].split()


def ticks_to_s(ticks: int) -> float:
    return ticks / _TICK


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far, None if it is gone (or not Linux)."""
    stat = proc_stat(pid)
    return None if stat is None else ticks_to_s(int(stat[1][11]) + int(stat[1][12]))


def own_cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class CpuMeter:
    """Cores each named process used between ``start()`` and ``stop()``; ``"self"`` is the caller."""

    def __init__(self, pids: Mapping[str, int]):
        self.pids = dict(pids)
        self._t0 = 0.0
        self._c0: dict[str, float | None] = {}
        self.cores: dict[str, float] = {}

    def _read(self) -> dict[str, float | None]:
        out: dict[str, float | None] = {name: cpu_seconds(pid) for name, pid in self.pids.items()}
        out["self"] = own_cpu_seconds()
        return out

    def start(self) -> None:
        self._t0, self._c0 = time.monotonic(), self._read()

    def stop(self) -> dict[str, float]:
        """Cores per process (1.0 = one core busy all the time) and their ``total``."""
        span = max(1e-9, time.monotonic() - self._t0)
        now = self._read()
        cores = {name: (c - c0) / span for name, c in now.items() if c is not None and (c0 := self._c0.get(name)) is not None}
        cores["total"] = sum(cores.values())
        self.cores = cores
        return cores
