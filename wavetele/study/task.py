"""One study run as a pure function: (effective scenario text, the files it names, code hash) → metrics and series.

This is what travels to a Dask worker. The scenario is the *effective* one (the base with
every override applied), written as canonical JSON in which each file the scenario names
(a delay trace, a jitter histogram, a CSV reference, a σ table) is replaced by
``file:<sha256>/<name>``; the contents travel beside it and the worker writes them into a
temporary folder of its own, so nothing depends on a filesystem shared with the client.
The run's key hashes the text and the code hash (:mod:`wavetele.study.codehash`): an edited
scenario, trace or control law gives a new key, a moved file the same one.

A worker whose own code hash differs from the task's refuses it; a run that raises returns
its traceback instead of a result, so one broken run never stops a study.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import socket
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wavetele.common.metrics import compute_metrics
from wavetele.common.metrics_extended import extended_metrics
from wavetele.common.scenario import Scenario, scenario_from_dict
from wavetele.kit.strict_json import json_safe
from wavetele.sim.lockstep import simulate
from wavetele.study.codehash import code_hash
from wavetele.study.formatting import TRACE_EVERY, TRACE_FIELDS

__all__ = ["FILE_PREFIX", "RunTask", "file_digest", "run_key", "run_task", "scenario_text", "worker_code"]

FILE_PREFIX = "file:"
_DEFAULT_SCHEDULE = "default"  # control.sigma_schedule's shipped table (part of the code hash)


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs, and nothing that names the client's files."""

    key: str  # run_key(code, text): names the stored result
    text: str  # the effective scenario, canonical JSON, named files as file:<sha256>/<name>
    code: str  # the client's code hash; a worker with another refuses the task
    files: dict[str, bytes] = field(default_factory=dict)  # sha256 → contents of each named file
    keep_series: bool = False  # return the decimated trace a figure shows


def run_key(code: str, text: str) -> str:
    """16 hex digits naming a run's result: its effective scenario and the code that runs it."""
    return hashlib.sha256(f"{code}\n{text}".encode()).hexdigest()[:16]


@functools.cache
def _digest_cached(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's contents (remembered while the file keeps its size and modification time)."""
    st = os.stat(path)
    return _digest_cached(str(path), st.st_mtime_ns, st.st_size)


def _named_files(node: Any, at: tuple = ()) -> list[tuple[tuple, str]]:
    """Where the scenario names a file: (location in the dict, path)."""
    found: list[tuple[tuple, str]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            names_file = k == "path" or (at == ("control",) and k == "sigma_schedule")
            if names_file and isinstance(v, str) and v and not (k == "sigma_schedule" and v == _DEFAULT_SCHEDULE):
                found.append(((*at, k), v))
            else:
                found += _named_files(v, (*at, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            found += _named_files(v, (*at, i))
    return found


def _put(data: Any, where: tuple, value: str) -> None:
    for part in where[:-1]:
        data = data[part]
    data[where[-1]] = value


def scenario_text(sc: Scenario) -> tuple[str, dict[str, str]]:
    """The canonical text of an effective scenario and the files it names (sha256 → path on this machine)."""
    data = sc.to_dict()
    files: dict[str, str] = {}
    for where, path in _named_files(data):
        digest = file_digest(path)
        files[digest] = path
        _put(data, where, f"{FILE_PREFIX}{digest}/{Path(path).name}")
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False), files


def build_from_text(text: str, files: dict[str, bytes], folder: Path) -> Scenario:
    """The scenario of a task, its named files written under ``folder`` (each checked against its hash)."""
    data = json.loads(text)
    for where, ref in _named_files(data):
        if not ref.startswith(FILE_PREFIX):
            raise ValueError(f"{'.'.join(map(str, where))} names {ref!r}, not a file carried by the task")
        digest, _, name = ref[len(FILE_PREFIX) :].partition("/")
        content = files.get(digest)
        if content is None or hashlib.sha256(content).hexdigest() != digest:
            raise ValueError(f"{'.'.join(map(str, where))}: the task carries no file with sha256 {digest}")
        target = folder / digest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(content)
        _put(data, where, str(target))
    return scenario_from_dict(data, source="study run")


def _trace(series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {
        k: v[::TRACE_EVERY].astype(np.float32)  # plots need no more, and the study folder stays small
        for k, v in series.items()
        if k in TRACE_FIELDS or k.rsplit(".", 1)[0] in TRACE_FIELDS
    }


def worker_code() -> dict[str, str]:
    """This process's code hash, host and pid (what a cluster's workers are checked for before a study)."""
    return {"code": code_hash(), "host": socket.gethostname(), "pid": str(os.getpid())}


def run_task(task: RunTask) -> dict:
    """Simulate one run: ``metrics``, ``packets`` and (if asked) ``series``, or ``error`` with the traceback."""
    here = code_hash()
    where = f"{socket.gethostname()} pid {os.getpid()}"
    if task.code != here:
        return {
            "key": task.key,
            "refused": True,
            "error": f"CodeMismatch: the worker on {where} runs wavetele code {here}, the study was planned with {task.code}; "
            "install the same wavetele source on every worker",
        }
    try:
        with tempfile.TemporaryDirectory(prefix="wavetele-run-") as tmp:
            sc = build_from_text(task.text, task.files, Path(tmp))
            t0, c0 = time.perf_counter(), time.process_time()
            result = simulate(sc)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        s = sc.stability
        metrics = compute_metrics(
            result.series,
            mode=sc.control.mode,
            max_position_m=s.max_position_m,
            growth_ratio=s.growth_ratio,
            generated_share=s.generated_share,
        )
        metrics.update(extended_metrics(result.series, sc))
        metrics["wall_s"] = wall
        metrics["cpu_s"] = cpu
        return {
            "key": task.key,
            "metrics": json_safe(metrics),
            "packets": json_safe(result.packets),
            "series": _trace(result.series) if task.keep_series else None,
            "worker": where,
        }
    except Exception:  # a broken run is reported with its traceback; the others go on
        return {"key": task.key, "error": traceback.format_exc(), "worker": where}
