"""Helpers of the recording tests: synthetic recordings, real processes on free 127.0.0.1 ports, cleanup by pid.

Processes start in their own process group, readiness is polled (the recorder's status
queryable, files appearing), stops use SIGINT, and every process is killed by pid in a
``finally``. Zenoh sessions only reach the endpoints a test names (never the default
rendezvous port another run may be using).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from wavetele.bench.recording import free_endpoint, local_argv, local_zenoh_config, query_status
from wavetele.bench.synth import synthetic_scenario, write_mcap
from wavetele.kit.zenoh_session import open_session

WAVETELE = [sys.executable, "-m", "wavetele.cli"]
SYNTH = [sys.executable, "-m", "wavetele.bench.synth"]
SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample.mcap"


def wait_for(cond: Callable[[], object], timeout_s: float, what: str, interval_s: float = 0.02):
    """Poll until ``cond()`` is truthy and return it; fail naming ``what`` otherwise."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(interval_s)


class Procs:
    """Child processes in their own process groups, logs in files; :meth:`close` kills whatever still runs, by pid."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        with (self.logdir / f"{name}.log").open("wb") as log:
            p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.logdir / f"{name}.log").read_text(errors="replace")

    def signal(self, name: str, sig: int) -> None:
        p = self.procs[name]
        if p.poll() is None:
            os.killpg(p.pid, sig)

    def wait(self, name: str, timeout_s: float = 30.0) -> int:
        try:
            return self.procs[name].wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} did not exit within {timeout_s:g} s; log:\n{self.log(name)}")

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.close()


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@pytest.fixture
def zsession(endpoint: str) -> Iterator[Callable[[str], zenoh.Session]]:
    """``zsession(session)`` opens a Zenoh session connected to the test's endpoint (closed at teardown)."""
    stack = contextlib.ExitStack()

    def open_one(session: str) -> zenoh.Session:
        return stack.enter_context(open_session(local_zenoh_config(session, connect=[endpoint])))

    with stack:
        yield open_one


def recorder_argv(
    out: Path, session: str, *, listen: str | None = None, connect: str | None = None, extra: tuple = ()
) -> list[str]:
    return [
        *WAVETELE,
        "record",
        "--out",
        str(out),
        *local_argv(session, listen=[listen] if listen else None, connect=[connect] if connect else None),
        *extra,
    ]


def wait_recorder(zs: zenoh.Session, session: str, proc: subprocess.Popen, timeout_s: float = 20.0) -> dict:
    """Poll the recorder's status queryable: it answers once its subscriber is declared."""

    def ready():
        assert proc.poll() is None, f"recorder exited early with {proc.returncode}"
        return query_status(zs, session, 0.3)

    return wait_for(ready, timeout_s, "the recorder to answer its status query")


@pytest.fixture(scope="session")
def synth_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 s synthetic session written as a recorder would (session ``synth``)."""
    path = tmp_path_factory.mktemp("synth") / "synth.mcap"
    write_mcap(path, synthetic_scenario(2.0))
    return path
