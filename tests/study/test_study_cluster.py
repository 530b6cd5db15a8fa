"""A study on a real Dask cluster: a scheduler and two workers as separate processes over TCP on 127.0.0.1.

``wavetele study --scheduler`` runs as a subprocess; one worker is SIGKILLed while runs are
still in flight; the study must still finish every run, with the same metrics, packet counts
and kept series as the same study run in one process. Then a cluster whose only workers run
other code is refused.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from distributed import Client

from wavetele.study import codehash
from wavetele.study.command import StudyConfig, run_study
from wavetele.study.runs import SERIES, run_dir
from wavetele.study.tcp_cluster import tcp_cluster

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]

N_RUNS = 10
SPEC = """
[study]
name = "cluster"
title = "Cluster study"
scenario = "paper-fig9"

[set]
"run.duration_s" = 8.0
"run.rate_hz" = 500.0

[grid]
mode = { key = "control.mode", values = ["wave", "wave-integral"] }
b = { key = "control.b", values = [1.0, 3.0, 10.0, 30.0, 75.0] }

[[output]]
kind = "matrix"
rows = "mode"
columns = "b"
metric = "tracking_rmse"

[[output]]
kind = "traces"
series = "mode"
where = { b = "10" }
fields = ["master.x", "slave.x"]
"""
TIMING = ("wall_s", "cpu_s")


def _stored(out: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text(encoding="utf-8")) for p in (out / "runs").glob("*/run.json")}


def _comparable(record: dict) -> dict:
    return {**record, "metrics": {k: v for k, v in record["metrics"].items() if k not in TIMING}}


def test_a_study_on_a_two_worker_cluster_survives_a_killed_worker_and_matches_the_local_run(write_spec, tmp_path):
    spec = write_spec(SPEC)
    out = tmp_path / "cluster"
    with tcp_cluster(2, log=tmp_path / "dask.log") as cluster:
        argv = [sys.executable, "-m", "wavetele", "study", str(spec), "--out", str(out), "--scheduler", cluster.address]
        env = {k: v for k, v in os.environ.items() if k != "DASK_SCHEDULER_ADDRESS"}
        study = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            deadline = time.monotonic() + 120
            while len(_stored(out)) < 2 and study.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            done_at_kill = len(_stored(out))
            with Client(cluster.address) as client:  # what the worker about to die is running
                address = next(a for a, pid in client.run(os.getpid).items() if pid == cluster.workers[1].pid)
                in_flight = client.processing([address])[address]
            cluster.kill_worker(1)
            stdout, stderr = study.communicate(timeout=150)
        finally:
            if study.poll() is None:
                study.kill()
                study.wait()
    assert study.returncode == 0, stderr
    assert 2 <= done_at_kill < N_RUNS, f"the worker was killed after {done_at_kill} of {N_RUNS} runs, not mid-study"
    assert in_flight, "the killed worker had no run in flight"
    assert f"{N_RUNS} runs simulated, 0 reused, 0 failed" in stdout
    assert f"{N_RUNS}/{N_RUNS} runs" in stderr and "runs/s" in stderr  # the progress lines
    on_cluster = _stored(out)
    assert len(on_cluster) == N_RUNS

    local = run_study(StudyConfig(specs=(str(spec),), out=tmp_path / "local", workers=1))
    assert local.outcome is not None and local.outcome.simulated == N_RUNS
    assert set(local.outcome.records) == set(on_cluster)
    for key, record in local.outcome.records.items():
        assert _comparable(on_cluster[key]) == _comparable(record), key
    kept = [k for k in on_cluster if (run_dir(out, k) / SERIES).exists()]
    assert len(kept) == 2
    for key in kept:
        a, b = np.load(run_dir(out, key) / SERIES), np.load(run_dir(tmp_path / "local", key) / SERIES)
        assert a.files == b.files and all(np.array_equal(a[f], b[f]) for f in a.files)


def test_a_cluster_whose_workers_run_other_code_is_refused(write_spec, tmp_path, monkeypatch):
    """The client believes its code is another: every worker differs from it, so nothing may run there.

    The cluster is found through ``DASK_SCHEDULER_ADDRESS``; without it this study would run on a local cluster."""
    spec = write_spec(SPEC.replace("values = [1.0, 3.0, 10.0, 30.0, 75.0]", "values = [10.0]"))
    monkeypatch.setattr(codehash, "code_hash", lambda: "0123456789abcdef")
    from wavetele.study import plan, runs

    monkeypatch.setattr(plan, "code_hash", codehash.code_hash)
    monkeypatch.setattr(runs, "code_hash", codehash.code_hash)
    from wavetele.common.config import ConfigError

    with tcp_cluster(1) as cluster, pytest.raises(ConfigError, match=r"no worker runs this wavetele code \(0123456789abcdef\)"):
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.address)  # Dask's convention instead of --scheduler
        run_study(StudyConfig(specs=(str(spec),), out=tmp_path / "out"))
    assert not list((tmp_path / "out").glob("runs/*/run.json"))


OTHER_CODE = """
import wavetele.study.task as task

task.code_hash = lambda: "0000000000000000"  # this worker runs other code than the client
"""


def test_a_worker_that_runs_other_code_gets_no_run(write_spec, tmp_path):
    """Two workers, one of them with other code (a preload replaces its code hash): every run goes to the other."""
    spec = write_spec(SPEC.replace("values = [1.0, 3.0, 10.0, 30.0, 75.0]", "values = [3.0, 10.0]"))
    preload = tmp_path / "other_code.py"
    preload.write_text(OTHER_CODE, encoding="utf-8")
    with tcp_cluster(2, worker_args={1: ["--preload", str(preload)]}) as cluster:
        argv = [
            sys.executable,
            "-m",
            "wavetele",
            "study",
            str(spec),
            "--out",
            str(tmp_path / "out"),
            "--scheduler",
            cluster.address,
        ]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "refusing workers that run other code" in done.stderr and "code 0000000000000000" in done.stderr
    assert "4 runs simulated, 0 reused, 0 failed" in done.stdout
    assert "CodeMismatch" not in done.stderr  # none was even sent there


def test_the_study_bench_runs_every_executor():
    """A small block of ``wavetele bench --only study``: every executor runs real tasks and gives a row."""
    from wavetele.bench.study import study_executors

    rows = study_executors(n_runs=2, duration_s=0.2, repeats=1, tiny=2, worker_counts=(1,))
    assert [(r["executor"], r["workers"]) for r in rows] == [
        ("in process", 1),
        ("process pool (before)", 1),
        ("dask, local cluster (default)", 1),
        ("dask, TCP cluster", 1),
    ]
    assert all(r["runs_per_s"] > 0 and r["startup_s"] >= 0 and r["cpu_ms_per_run"] > 0 for r in rows)
