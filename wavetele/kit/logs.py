"""The processes' logging: ``logging`` records to stderr and to the session, never written by the caller's thread.

Every record a ``wavetele.*`` logger takes goes into one bounded queue (``QueueHandler``): the
caller — a 1 kHz station loop among them — only formats the message and does a non-blocking
put; when the queue is full the record is dropped and counted, never waited for. One background
thread (``QueueListener``) takes records out and hands them to the targets:

* the console: ``<role>: message`` on stderr as the processes printed before (``warning:`` or
  ``error:`` after the role for those levels, unless logged with ``extra=PLAIN``), at the level ``-v/-q`` chose
  (``wavetele.kit.log_args``); a record logged with ``extra={"stdout": True}`` (a command's
  start or summary line that always went to stdout) is written there as it is;
* the session, while a process has one (:func:`publish_logs`): each record as a small msgpack
  map on ``wavetele/<session>/log/<role>`` (see :func:`log_payload`), which the recorder
  stores and the live view shows as ``foxglove.Log``; info and up, debug too with ``-v``.

Volume stays small because the sources are: the station loops log drops through
``RateLimitedLog`` (a line per reason per second) and state changes only on change.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import logging.handlers
import queue
import sys
import threading
from collections.abc import Callable, Iterator

from wavetele.kit.log_args import console_level

__all__ = [
    "PLAIN",
    "QUEUE_RECORDS",
    "STDOUT",
    "BoundedQueueHandler",
    "LogPipe",
    "SessionLogHandler",
    "close_current",
    "configure",
    "current",
    "log_payload",
    "publish_logs",
]

ROOT = "wavetele"  # every module's logger is below it (``wavetele.netem.proxy``, ``wavetele.kit.station_process``…)
QUEUE_RECORDS = 1000  # records waiting for the thread: seconds of any real source, so only a flood is dropped
PLAIN = {"tag": False}  # ``log.error(line, extra=PLAIN)``: no ``error:`` word after the role (a line users grep as it was)
STDOUT = {"stdout": True}  # ``log.info(line, extra=STDOUT)``: a command's own output line, to stdout as it is
FLUSH_S = 1.0  # how long closing waits for the thread to hand on what is queued


class BoundedQueueHandler(logging.handlers.QueueHandler):
    """A ``QueueHandler`` that never blocks: a full queue drops the record and counts it."""

    def __init__(self, q: queue.Queue):
        super().__init__(q)
        self.dropped = 0

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            self.queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1  # a plain int: the GIL makes += safe enough for a counter read at the end


class _Console(logging.Handler):
    """``<role>: message`` on stderr (or the message alone on stdout), the streams looked up at each record."""

    def __init__(self, role: str, level: int):
        super().__init__(level)
        self.role = role

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
            if getattr(record, "stdout", False):
                stream, line = sys.stdout, msg
            else:
                lv = record.levelno if getattr(record, "tag", True) else logging.INFO
                tag = "error: " if lv >= logging.ERROR else "warning: " if lv >= logging.WARNING else ""
                stream, line = sys.stderr, f"{self.role}: {tag}{msg}"
            stream.write(line + "\n")
            stream.flush()
        except Exception:
            self.handleError(record)


def log_payload(record: logging.LogRecord, role: str, dropped: int = 0) -> dict:
    """The map published on ``log/<role>``: ``t_ns`` (wall clock, ns), ``level`` (Python's number: 10 debug … 50
    critical), ``name`` (the process's role), ``logger``, ``msg`` (formatted, with any traceback), ``file``,
    ``line``, and ``dropped`` (records this process lost to a full queue so far)."""
    return {
        "t_ns": round(record.created * 1e9),
        "level": record.levelno,
        "name": role,
        "logger": record.name,
        "msg": record.getMessage(),
        "file": record.pathname,
        "line": record.lineno,
        "dropped": dropped,
    }


class SessionLogHandler(logging.Handler):
    """Puts each record (as :func:`log_payload`, msgpack) with ``put``; runs on the listener's thread only."""

    def __init__(self, put: Callable[[bytes], object], role: str, level: int, dropped: Callable[[], int] = lambda: 0):
        super().__init__(level)
        import msgpack  # here, not at the top: the CLI imports this module before any command runs

        self._pack = msgpack.Packer().pack
        self.put, self.role, self.dropped = put, role, dropped
        self.published = 0
        self.failed = 0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.put(self._pack(log_payload(record, self.role, self.dropped())))
            self.published += 1
        except Exception:  # a closing session: nowhere to say so but the count
            self.failed += 1


class _Listener(logging.handlers.QueueListener):
    """The thread: hands each record to every current target; an ``Event`` in the queue is a flush marker."""

    def __init__(self, q: queue.Queue):
        super().__init__(q, respect_handler_level=True)
        self.targets: list[logging.Handler] = []
        self.failures = 0

    def handle(self, record) -> None:
        if isinstance(record, threading.Event):
            record.set()
            return
        for h in list(self.targets):
            if record.levelno >= h.level:
                try:
                    h.handle(record)
                except Exception:  # a failing target must not end the thread: the others still get their records
                    self.failures += 1


class LogPipe:
    """The queue, its thread and its targets for one process (see the module doc)."""

    def __init__(self, role: str, verbosity: int, maxsize: int = QUEUE_RECORDS, console: bool = True):
        self.role, self.verbosity = role, verbosity
        self.queue: queue.Queue = queue.Queue(maxsize)
        self.handler = BoundedQueueHandler(self.queue)
        self.listener = _Listener(self.queue)
        self.console = _Console(role, console_level(verbosity)) if console else None
        if self.console is not None:
            self.listener.targets.append(self.console)
        self.logger = logging.getLogger(ROOT)
        self.logger.addHandler(self.handler)
        self._level()
        self.listener.start()
        self._closed = False

    @property
    def dropped(self) -> int:
        return self.handler.dropped

    def _level(self) -> None:
        levels = [h.level for h in self.listener.targets] or [logging.WARNING]
        self.logger.setLevel(min(levels))  # below every target's level nothing is even formatted

    def add(self, target: logging.Handler) -> None:
        self.listener.targets.append(target)
        self._level()

    def remove(self, target: logging.Handler) -> None:
        with contextlib.suppress(ValueError):
            self.listener.targets.remove(target)
        self._level()

    def flush(self, timeout_s: float = FLUSH_S) -> bool:
        """Wait until the thread has handed on every record queued before this call; False on timeout."""
        if self._closed:
            return True
        done = threading.Event()
        try:
            self.queue.put(done, timeout=timeout_s)
        except queue.Full:
            return False
        return done.wait(timeout_s)

    def close(self) -> None:
        """Flush, stop the thread, say what was dropped, detach from the ``wavetele`` logger."""
        global _PIPE
        if self._closed:
            return
        self.flush()
        self._closed = True
        if _PIPE is self:  # a later ``publish_logs`` (a run called in this process after a command) makes a new one
            _PIPE = None
        self.logger.removeHandler(self.handler)
        with contextlib.suppress(queue.Full):  # a thread stuck in a target: leave it (a daemon), never hang here
            self.queue.put(self.listener._sentinel, timeout=FLUSH_S)
        if self.listener._thread is not None:
            self.listener._thread.join(FLUSH_S)
            self.listener._thread = None
        if self.dropped and self.console is not None:
            sys.stderr.write(f"{self.role}: warning: {self.dropped} log record(s) dropped (log queue full)\n")


_PIPE: LogPipe | None = None


def current() -> LogPipe | None:
    return _PIPE


def close_current() -> None:
    """Close and forget this process's pipe (a test that builds its own wants no other listener on ``wavetele``)."""
    global _PIPE
    if _PIPE is not None:
        _PIPE.close()
        _PIPE = None


def configure(role: str, verbosity: int = 0, *, maxsize: int = QUEUE_RECORDS, console: bool = True) -> LogPipe:
    """Route ``wavetele.*`` records through a new pipe (closing any earlier one); closed at exit at the latest."""
    global _PIPE
    if _PIPE is not None:
        _PIPE.close()
    _PIPE = LogPipe(role, verbosity, maxsize, console)
    atexit.register(_PIPE.close)
    return _PIPE


@contextlib.contextmanager
def publish_logs(session, key: str, role: str) -> Iterator[SessionLogHandler]:
    """While inside: every record also goes to ``key`` (``SessionKeys.log(role)``) on ``session``.

    A process run outside the CLI (a test calling ``run`` directly) gets a pipe at verbosity 0 here."""
    from wavetele.kit.zenoh_session import declare_data_publisher

    pipe = _PIPE or configure(role)
    pub = declare_data_publisher(session, key)
    target = SessionLogHandler(pub.put, role, logging.DEBUG if pipe.verbosity >= 1 else logging.INFO, lambda: pipe.dropped)
    pipe.add(target)
    try:
        yield target
    finally:
        pipe.flush()
        pipe.remove(target)
        pub.undeclare()
