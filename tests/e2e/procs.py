"""Test helpers for real wavetele processes: free ports, process groups, polling, cleanup by pid."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

WAVETELE = [sys.executable, "-m", "wavetele.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond: Callable[[], bool], timeout: float, what: str, interval: float = 0.02) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


def run_command(argv: list[str], *, timeout: float, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``subprocess.run(argv, capture_output=True, text=True)`` for a command that starts processes of its own.

    ``wavetele run``'s children live in process groups of their own, so the SIGKILL ``subprocess.run`` sends on a
    timeout (or when the test's own timeout interrupts it) would leave them running: at 1 kHz and real-time
    priority, beside the tests that come next. Here the command is stopped as a user stops it instead: SIGTERM (a
    graceful stop), a second SIGTERM (its children killed at once), then SIGKILL."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException:
        for sig, grace_s in ((signal.SIGTERM, 20.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if proc.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.communicate(timeout=grace_s)
        raise
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


class Procs:
    """Starts processes in their own process groups; ``close`` stops them all (SIGINT, then SIGKILL)."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], *, prefix: list[str] | None = None) -> subprocess.Popen:
        with (self.logdir / f"{name}.log").open("wb") as log:
            p = subprocess.Popen([*(prefix or []), *argv], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.logdir / f"{name}.log").read_text(errors="replace")

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        p = self.procs[name]
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, sig)
        try:
            return p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            return p.wait(timeout=5)

    def wait(self, name: str, timeout: float) -> int:
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop(name)
            raise

    def close(self) -> None:
        for name in list(self.procs):
            self.stop(name, timeout=5.0)


@contextlib.contextmanager
def procs(tmp_path: Path) -> Iterator[Procs]:
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.close()


@contextlib.contextmanager
def probe_beside(seconds: float, out: Path, *, rt_priority: int = 10, start_in_s: float = 0.1) -> Iterator[dict]:
    """A bare probe loop (``wavetele.kit.probe``) running while the block runs; its loop summary fills the dict after.

    Timing is judged against it: on this kind of host a bare 1 kHz loop alone is milliseconds late at p99 on a bad day.
    Its tick 0 is ``start_in_s`` from now, at the wall-clock time the dict holds as ``start_at_ns`` from the start: a
    block that waits for it and lasts ``seconds`` shares the probe's window, so a stall of the host puts as many late
    samples in each."""
    start_at_ns = time.time_ns() + round(start_in_s * 1e9)
    summary: dict = {"start_at_ns": start_at_ns}
    argv = [sys.executable, "-m", "wavetele.kit.probe", "--duration", f"{seconds}", "--start-at-ns", str(start_at_ns)]
    proc = subprocess.Popen([*argv, "--rt-priority", str(rt_priority), "--summary-json", str(out)], start_new_session=True)
    try:
        yield summary
    finally:
        try:
            proc.wait(timeout=seconds + 30)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        if out.exists():
            summary.update(json.loads(out.read_text())["loop"])
