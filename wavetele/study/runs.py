"""Running a study's runs as Dask tasks and keeping each result under ``DIR/runs/<key>/``, so a rerun resumes.

A run's key hashes its effective scenario (with the contents of the files it names) and the
code (:mod:`wavetele.study.plan`, :mod:`wavetele.study.codehash`). Its record (``run.json``:
base scenario, effective overrides, metrics, packet counts, wall time) is written atomically
by this process when the run's result comes back; a run whose record exists is not simulated
again (unless ``force``), so an interrupted study loses only the runs in flight and a
changed scenario reruns only what changed.

Where the runs go: an existing Dask cluster (``scheduler``, or Dask's own
``DASK_SCHEDULER_ADDRESS`` / ``scheduler-address`` setting), else a local cluster of
``workers`` single-threaded worker processes (the simulator is pure Python: threads would
share one GIL), else, with ``workers=1``, this process (debugging, profiling). Each task is
:func:`wavetele.study.task.run_task` of a :class:`~wavetele.study.task.RunTask` that carries
the scenario text and its files, so workers share no filesystem with the client. A worker
whose code hash differs is refused; a run that raises is reported with its scenario and
traceback (``runs/<key>/error.txt``), not stored, and retried by the next invocation. A worker
lost mid-run is Dask's to handle: the scheduler gives its tasks to another worker.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wavetele.analysis.runfiles import load_npz, save_series
from wavetele.common.config import ConfigError
from wavetele.kit.strict_json import json_safe
from wavetele.study.codehash import code_hash
from wavetele.study.plan import Run
from wavetele.study.progress import RunProgress
from wavetele.study.task import RunTask, file_digest, run_task, worker_code

__all__ = [
    "Outcome",
    "dask_client",
    "load_series",
    "make_task",
    "resolve_scheduler",
    "run_all",
    "run_dir",
    "run_on_client",
    "stored_record",
    "workers_with_this_code",
]

RECORD = "run.json"
SERIES = "series.npz"
ERROR = "error.txt"
WAIT_FOR_WORKERS_S = 60.0
# Dask settings of the local cluster (the nannies pass them on to their workers), measured on 2 cores (docs/benchmarks.md):
# the workers' statistical profiler samples the running thread every 10 ms, which cost 20–30 % more CPU per run of
# the pure-Python simulator; the 20 ms event-loop tick and the 0.1–0.5 s monitors kept an idle 2-worker cluster at
# 0.12 cores, 0.02 with these (a worker's memory is checked every second: runs use tens of MB)
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    # Dask's nanny writes these (MALLOC_TRIM_THRESHOLD_, OMP_NUM_THREADS, …) into this process's own environment
    # before it spawns a worker, so every process started afterwards inherits them: MALLOC_TRIM_THRESHOLD_ turns
    # off glibc's dynamic mmap threshold in the recorder and the stations a session starts later (found by
    # tests/unit/test_allocator.py failing after the study tests). The simulator's workers need none of them.
    "distributed.nanny.pre-spawn-environ": {},
}  # an existing cluster with no worker after this long is an error, not a hang


def run_dir(out: Path, key: str) -> Path:
    return out / "runs" / key


def stored_record(out: Path, run: Run) -> dict | None:
    """The stored record of a run, if it finished before (with its trace, when the run keeps one)."""
    d = run_dir(out, run.key)
    try:
        record = json.loads((d / RECORD).read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    if run.keep_series and not (d / SERIES).exists():
        return None
    return record


def load_series(out: Path, key: str) -> dict[str, np.ndarray]:
    """The kept per-tick series of a run (every ``TRACE_EVERY``-th tick of ``TRACE_FIELDS``)."""
    return load_npz(run_dir(out, key) / SERIES)[0]


def make_task(run: Run, code: str | None = None) -> RunTask:
    """The task of a run, with the contents of the files it names (failing if one changed since planning)."""
    files = {}
    for digest, path in run.files:
        content = Path(path).read_bytes()
        if file_digest(path) != digest:
            raise ConfigError(path, "", "changed since the study was planned; run the study again")
        files[digest] = content
    return RunTask(run.key, run.text, code or code_hash(), files, run.keep_series)


def _store(out: Path, run: Run, result: dict) -> dict:
    record = json_safe(
        {
            "key": run.key,
            "scenario": run.scenario,
            "overrides": run.overrides,
            "metrics": result["metrics"],
            "packets": result["packets"],
        }
    )
    d = run_dir(out, run.key)
    d.mkdir(parents=True, exist_ok=True)
    if run.keep_series and result.get("series") is not None:
        save_series(d / SERIES, result["series"], {"key": run.key})
    tmp = d / f"{RECORD}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    tmp.replace(d / RECORD)
    (d / ERROR).unlink(missing_ok=True)
    return record


def _describe(run: Run) -> str:
    coords = ", ".join(f"{k}={v}" for k, v in run.coords.items())
    sets = "; ".join(f"{k} = {json.dumps(v, ensure_ascii=False)}" for k, v in run.overrides.items())
    return f"run {run.key} of study {run.study} ({coords}): scenario {run.scenario} with {sets or 'no overrides'}"


def _store_failure(out: Path, run: Run, error: str) -> None:
    d = run_dir(out, run.key)
    d.mkdir(parents=True, exist_ok=True)
    (d / ERROR).write_text(f"{_describe(run)}\n\neffective scenario:\n{run.text}\n\n{error.rstrip()}\n", encoding="utf-8")


@dataclass
class Outcome:
    records: dict[str, dict] = field(default_factory=dict)  # key → record
    failures: dict[str, str] = field(default_factory=dict)  # key → the error's last line
    tracebacks: dict[str, str] = field(default_factory=dict)  # key → the whole traceback (also in runs/<key>/error.txt)
    simulated: int = 0
    reused: int = 0
    where: str = "this process"  # what ran them: this process, a local cluster of N workers, tcp://…


def resolve_scheduler(scheduler: str | None) -> str | None:
    """The cluster to use: the one asked for, else Dask's ``scheduler-address`` (``DASK_SCHEDULER_ADDRESS``), else none."""
    if scheduler:
        return scheduler
    env = os.environ.get("DASK_SCHEDULER_ADDRESS")
    if env:
        return env
    import dask

    return dask.config.get("scheduler-address", None) or None


def workers_with_this_code(client: Any, code: str) -> tuple[list[str], list[str]]:
    """The addresses of the cluster's workers that run this code, and the others; raises naming them if none does."""
    client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
    seen: dict[str, dict[str, str]] = client.run(worker_code)
    good = [addr for addr, w in seen.items() if w["code"] == code]
    bad = [f"{addr} ({w['host']} pid {w['pid']}: code {w['code']})" for addr, w in seen.items() if w["code"] != code]
    if not good:
        raise ConfigError(
            "the Dask cluster",
            str(client.scheduler.address),
            f"no worker runs this wavetele code ({code}); refused: {', '.join(bad)}. Install the same source on every worker",
        )
    if bad:
        print(f"wavetele study: refusing workers that run other code than {code}: {', '.join(bad)}", file=sys.stderr)
    return good, bad


@contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[tuple[Any, str]]:
    """A client of ``scheduler``'s cluster, or of a local cluster of ``workers`` processes; and a phrase saying which."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout=WAIT_FOR_WORKERS_S) as client:
            yield client, scheduler
        return
    environ = dict(os.environ)  # a nanny also sets PYTHONHASHSEED and its parent's pid here before each spawn
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,  # the simulator holds the GIL: one run per process
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # Dask's HTTP server always listens; on a free loopback port, not :8787
            scheduler_kwargs={"dashboard": False},
            # the study reports what matters itself (a run's traceback, a run lost with its workers); Dask's own
            # errors here were heartbeats racing the shutdown
            silence_logs=logging.CRITICAL,
        )
    try:
        with cluster, Client(cluster) as client:
            yield client, f"a local Dask cluster of {workers} worker processes"
    finally:
        os.environ.clear()
        os.environ.update(environ)


def run_on_client(client: Any, tasks: list[RunTask], done: Callable[[dict], None]) -> None:
    """Run the tasks on the client's cluster (on the workers with this code), calling ``done`` with each result."""
    from distributed import as_completed

    good, bad = workers_with_this_code(client, tasks[0].code)
    pinned = {"workers": good, "allow_other_workers": False}
    token = uuid.uuid4().hex[:8]
    futures = {
        client.submit(run_task, t, key=f"wavetele-run-{t.key}-{token}", pure=False, **(pinned if bad else {})): t for t in tasks
    }
    retried: set[str] = set()
    queue = as_completed(futures)
    for fut in queue:
        task = futures.pop(fut)
        try:
            result = fut.result()
        except Exception as exc:  # lost on every worker it was given to, or not deserialisable: the run failed
            result = {"key": task.key, "error": f"{type(exc).__name__}: {exc} (on the cluster)"}
        fut.release()
        if result.get("refused") and task.key not in retried:  # a worker that joined later with other code
            retried.add(task.key)
            print(f"wavetele study: {result['error']}; run {task.key} goes to the workers checked before", file=sys.stderr)
            again = client.submit(run_task, task, key=f"wavetele-run-{task.key}-{token}-again", pure=False, **pinned)
            futures[again] = task
            queue.add(again)
            continue
        done(result)


def run_all(
    runs: list[Run],
    out: Path,
    *,
    workers: int,
    force: bool = False,
    scheduler: str | None = None,
    progress: RunProgress | None = None,
) -> Outcome:
    """Every run's record: stored ones reused, the others simulated (see the module's docstring for where)."""
    result = Outcome()
    todo: dict[str, Run] = {}
    for run in runs:
        if run.key in result.records or run.key in todo:
            continue
        stored = None if force else stored_record(out, run)
        if stored is None:
            todo[run.key] = run
        else:
            result.records[run.key] = stored
            result.reused += 1
    if progress is not None:
        progress.start(len(todo), result.reused)

    def finished(res: dict) -> None:
        run = todo[res["key"]]
        if "error" in res:
            error = res["error"].rstrip()
            result.failures[run.key] = error.splitlines()[-1] if error else "failed"
            result.tracebacks[run.key] = error
            _store_failure(out, run, error)
            message = f"FAILED {_describe(run)}\n{error}\n(also in {run_dir(out, run.key) / ERROR})"
            if progress is not None:
                progress.log(message)
            else:
                print(message, file=sys.stderr)
        else:
            result.records[run.key] = _store(out, run, res)
            result.simulated += 1
        if progress is not None:
            progress.update(result.simulated, len(result.failures))

    if not todo:
        return result
    code = code_hash()
    tasks = [make_task(run, code) for run in todo.values()]
    scheduler = resolve_scheduler(scheduler)
    if scheduler is None and (workers <= 1 or len(tasks) == 1):
        for task in tasks:
            finished(run_task(task))
        return result
    with dask_client(scheduler, min(workers, len(tasks))) as (client, result.where):
        run_on_client(client, tasks, finished)
    return result
