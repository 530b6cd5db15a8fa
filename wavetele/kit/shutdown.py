"""Signal handling shared by every long-running process: first SIGINT/SIGTERM asks to stop, a second exits at once;
SIGHUP (the terminal or the parent gone) asks to stop however often it comes."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
from collections.abc import Callable

__all__ = ["PARENT_PID_ENV", "GracefulStop", "stop_with_parent"]

PARENT_PID_ENV = "WAVETELE_STOP_WITH_PID"  # set by ``wavetele run`` for its children: its own pid
_PR_SET_PDEATHSIG = 1


def stop_with_parent() -> None:
    """A child of ``wavetele run`` (named in ``WAVETELE_STOP_WITH_PID``) gets SIGHUP, a graceful stop, when the run dies.

    A run killed by SIGKILL or the OOM killer cannot stop its children, and netem and the recorder have no
    duration: they ran on with nobody to stop them. The kernel's parent-death signal (Linux) stops them instead,
    and the recorder still closes its file. It is SIGHUP, which never escalates and is ignored after the first:
    the kernel sends it again as the child is handed from one of the dying run's threads to the next (seen: two
    within 20 ms; as SIGTERM the second made every child exit at once, its recording truncated). Elsewhere, or
    for a process started by hand, nothing changes.
    """
    parent = os.environ.pop(PARENT_PID_ENV, "")  # not for what this process starts in turn
    if not parent.isdigit() or not sys.platform.startswith("linux"):
        return
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGHUP, 0, 0, 0)
    if os.getppid() != int(parent):  # the run died before the request was made: it would never fire
        os.kill(os.getpid(), signal.SIGHUP)


class GracefulStop:
    """``with GracefulStop() as stop:`` … ``while not stop.is_set():`` …"""

    def __init__(self, name: str):
        self.name = name
        self.event = threading.Event()
        self.signal_name = ""
        self.before_exit: Callable[[], object] | None = None  # an orchestrator's: kill the children it started
        self._previous: dict[int, object] = {}

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()

    def _handle(self, signum, frame) -> None:
        if self.event.is_set():
            sys.stderr.write(f"{self.name}: second {signal.Signals(signum).name}, exiting now\n")
            sys.stderr.flush()
            if self.before_exit is not None:
                with contextlib.suppress(Exception):  # exiting now matters more
                    self.before_exit()
            os._exit(128 + signum)
        self.signal_name = signal.Signals(signum).name
        self.event.set()

    def _hangup(self, signum, frame) -> None:
        # the rest of them ignored for good, even after this block restores the handlers: a late one would
        # otherwise end the process while it finishes (a recorder closing its file)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        self._previous.pop(signal.SIGHUP, None)
        if not self.event.is_set():
            self.signal_name = "SIGHUP"
            self.event.set()

    def __enter__(self) -> GracefulStop:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
            if hasattr(signal, "SIGHUP"):  # not on Windows
                self._previous[signal.SIGHUP] = signal.signal(signal.SIGHUP, self._hangup)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
