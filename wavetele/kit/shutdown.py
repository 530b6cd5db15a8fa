"""Signal handling shared by every long-running process: first SIGINT/SIGTERM asks to stop, a second exits at once."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable

__all__ = ["GracefulStop"]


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

    def __enter__(self) -> GracefulStop:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
