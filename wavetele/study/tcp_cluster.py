"""A real Dask cluster on this machine: ``dask scheduler`` and ``dask worker`` as separate processes over TCP.

What the study bench measures against, and what the cluster test kills a worker of: the same
setup as a cluster of machines, only on 127.0.0.1 (a free port, no dashboard, one thread per
worker and no nanny, so a killed worker stays dead). Each process gets its own session and
is stopped by its pid (SIGTERM, then SIGKILL), never by name.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from wavetele.study.runs import LOCAL_CLUSTER_CONFIG

__all__ = ["TcpCluster", "free_port", "tcp_cluster"]

HOST = "127.0.0.1"
READY_TIMEOUT_S = 60.0
_NO_DASHBOARD = ("--no-dashboard", "--dashboard-address", f"{HOST}:0")  # its HTTP server still listens: not on :8787


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _dask_cli() -> list[str]:
    """``dask`` of this interpreter (``python -m dask``: the same install, whatever PATH says)."""
    return [sys.executable, "-m", "dask"]


@dataclass
class TcpCluster:
    address: str  # tcp://127.0.0.1:PORT
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen] = field(default_factory=list)

    def kill_worker(self, i: int) -> None:
        """SIGKILL one worker process (as a crashed machine would vanish)."""
        self.workers[i].send_signal(signal.SIGKILL)
        self.workers[i].wait(timeout=10)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=10)


def _wait_for(address: str, n_workers: int, procs: list[subprocess.Popen]) -> None:
    from distributed import Client

    deadline = time.monotonic() + READY_TIMEOUT_S
    while True:  # the scheduler's port opens a moment after the process starts
        dead = [p.args for p in procs if p.poll() is not None]
        if dead:
            raise RuntimeError(f"a cluster process exited at start: {dead}")
        try:
            with socket.create_connection((HOST, int(address.rsplit(":", 1)[1])), timeout=1):
                break
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no Dask scheduler on {address} after {READY_TIMEOUT_S:.0f} s") from None
            time.sleep(0.1)
    with Client(address, timeout=READY_TIMEOUT_S) as client:
        client.wait_for_workers(n_workers, timeout=max(1.0, deadline - time.monotonic()))


@contextmanager
def tcp_cluster(
    n_workers: int, *, log: Path | None = None, worker_args: dict[int, list[str]] | None = None
) -> Iterator[TcpCluster]:
    """A scheduler and ``n_workers`` single-threaded workers on 127.0.0.1, ready (every worker connected).

    ``worker_args`` adds arguments to some workers' command lines (worker index → arguments)."""
    port = free_port()
    address = f"tcp://{HOST}:{port}"
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115 — closed below, after the processes
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    for key, value in LOCAL_CLUSTER_CONFIG.items():  # the settings the local cluster uses (docs/study-howto.md)
        env["DASK_" + key.upper().replace(".", "__").replace("-", "_")] = str(value)
    common = {"stdout": out, "stderr": out, "start_new_session": True, "env": env}
    cli = _dask_cli()
    scheduler = subprocess.Popen([*cli, "scheduler", "--host", HOST, "--port", str(port), *_NO_DASHBOARD], **common)
    cluster = TcpCluster(address, scheduler)
    try:
        for i in range(n_workers):
            argv = [*cli, "worker", address, "--host", HOST, "--nthreads", "1", "--no-nanny", *_NO_DASHBOARD]
            argv += ["--name", f"w{i}", "--death-timeout", "60", *(worker_args or {}).get(i, [])]
            cluster.workers.append(subprocess.Popen(argv, **common))
        _wait_for(address, n_workers, [scheduler, *cluster.workers])
        yield cluster
    finally:
        for p in cluster.workers:
            _stop(p)
        _stop(scheduler)
        if log:
            out.close()  # type: ignore[union-attr]
