"""Running a study's runs in parallel and keeping each result under ``DIR/runs/<key>/``, so a rerun resumes.

A run's record (``run.json``: base scenario, effective overrides, metrics, packet counts,
wall time) is written atomically when the run ends; a run whose record exists is not
simulated again (unless ``rerun``). An interrupted study loses only the runs in flight.
Runs go to worker processes started with ``spawn`` (nothing inherited but the arguments),
one per core by default; a failing run is reported and not stored, so the next
invocation retries it.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from wavetele.analysis.runfiles import json_safe, load_npz, save_series
from wavetele.common.metrics import compute_metrics
from wavetele.common.metrics_extended import extended_metrics
from wavetele.sim.lockstep import simulate
from wavetele.study.formatting import TRACE_EVERY, TRACE_FIELDS
from wavetele.study.plan import Run, build_scenario

__all__ = ["Outcome", "execute", "load_series", "run_all", "run_dir", "stored_record"]

RECORD = "run.json"
SERIES = "series.npz"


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


def _trace(series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {
        k: v[::TRACE_EVERY].astype(np.float32)  # plots need no more, and the study folder stays small
        for k, v in series.items()
        if k in TRACE_FIELDS or k.rsplit(".", 1)[0] in TRACE_FIELDS
    }


def execute(out: Path, run: Run) -> dict:
    """Simulate one run, store its record (and its trace if asked), return the record."""
    sc = build_scenario(run.scenario, run.overrides, source=f"run {run.key}")
    t0, c0 = time.perf_counter(), time.process_time()
    result = simulate(sc)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = sc.stability
    metrics = compute_metrics(result.series, mode=sc.control.mode, max_position_m=s.max_position_m, growth_ratio=s.growth_ratio)
    metrics.update(extended_metrics(result.series, sc))
    metrics["wall_s"] = wall
    metrics["cpu_s"] = cpu
    record = json_safe(
        {"key": run.key, "scenario": run.scenario, "overrides": run.overrides, "metrics": metrics, "packets": result.packets}
    )
    d = run_dir(out, run.key)
    d.mkdir(parents=True, exist_ok=True)
    if run.keep_series:
        save_series(d / SERIES, _trace(result.series), {"key": run.key})
    tmp = d / f"{RECORD}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    tmp.replace(d / RECORD)
    return record


@dataclass
class Outcome:
    records: dict[str, dict] = field(default_factory=dict)  # key → record
    failures: dict[str, str] = field(default_factory=dict)  # key → error
    simulated: int = 0
    reused: int = 0


def run_all(
    runs: list[Run], out: Path, *, workers: int, rerun: bool = False, progress: Callable[[float, str], None] | None = None
) -> Outcome:
    """Every run's record: stored ones reused, the others simulated over ``workers`` processes."""
    result = Outcome()
    todo: dict[str, Run] = {}
    for run in runs:
        if run.key in result.records or run.key in todo:
            continue
        stored = None if rerun else stored_record(out, run)
        if stored is None:
            todo[run.key] = run
        else:
            result.records[run.key] = stored
            result.reused += 1
    total = len(todo)

    def finished(key: str, record: dict | None, error: str | None) -> None:
        if record is not None:
            result.records[key] = record
            result.simulated += 1
        else:
            result.failures[key] = error or "failed"
        if progress is not None:
            done = result.simulated + len(result.failures)
            progress(done / total, f"{done}/{total} runs ({result.reused} stored, {len(result.failures)} failed)")

    if workers <= 1 or total <= 1:
        for key, run in todo.items():
            try:
                finished(key, execute(out, run), None)
            except Exception as exc:  # a broken run must not stop the study; it is reported
                finished(key, None, f"{type(exc).__name__}: {exc}")
        return result
    with ProcessPoolExecutor(max_workers=min(workers, total), mp_context=get_context("spawn")) as pool:
        futures: dict[Future, str] = {pool.submit(execute, out, run): key for key, run in todo.items()}
        try:
            for f in as_completed(futures):
                exc = f.exception()
                finished(futures[f], None if exc else f.result(), f"{type(exc).__name__}: {exc}" if exc else None)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return result
