"""The study executors side by side: runs per second and the cost of each task, on the same runs in one sitting.

Executors: one process (``--workers 1``), the process pool the study used before Dask
(``ProcessPoolExecutor``, spawn, started per study as it was), a local Dask cluster (the
default, started per study: :func:`wavetele.study.runs.dask_client`), and an existing TCP
cluster on 127.0.0.1 (``dask scheduler`` + ``dask worker`` processes, started once, the way a
cluster is used; a study only connects). Each with 1 and 2 worker processes, the blocks
interleaved so every executor sees the same load; medians over ``repeats``.

Every task is :func:`wavetele.study.task.run_task` of a real run (paper-fig9, each with its own
seed), as a study sends it. Columns: ``startup`` is what a study pays before its first run
(start the pool or cluster, or connect, and one near-empty run per worker so each has imported
the simulator) plus the shutdown after its last; ``runs/s`` counts it, ``runs/s after
startup`` does not. On a shared machine wall times move with the other jobs' load, CPU times
much less, so both are given: ``sim CPU/run`` is the median of the simulations' own CPU time as
each worker measured it (what a worker's other threads take from a run shows there); ``CPU/run``
is the CPU of every process involved (this one, the pool's or cluster's workers, the TCP
cluster's scheduler; from ``/proc``) over the block, per run. Per-task overhead: the CPU of all
those processes for ``tiny`` near-empty runs (10 ms of simulated time) on the started executor,
minus the same runs' CPU in one process, per run: what scheduling, transfer and result handling
cost each task (``task wall`` is the wall time per near-empty run and worker, beside it).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import replace
from multiprocessing import get_context

from wavetele.common.scenario import load_scenario
from wavetele.kit.cpu import cpu_seconds, proc_stat
from wavetele.study.codehash import code_hash
from wavetele.study.runs import dask_client, run_on_client
from wavetele.study.task import RunTask, run_key, run_task, scenario_text
from wavetele.study.tcp_cluster import tcp_cluster

Run = Callable[[list[RunTask]], None]  # runs tasks on a started executor

__all__ = ["study_executors", "tasks"]


def tasks(n: int, duration_s: float, *, base: str = "paper-fig9", first_seed: int = 0) -> list[RunTask]:
    """``n`` distinct runs of ``base`` (seeds ``first_seed``…), as the study would send them."""
    sc = load_scenario(base)
    code = code_hash()
    out = []
    for seed in range(first_seed, first_seed + n):
        s = replace(sc, run=replace(sc.run, duration_s=duration_s, seed=seed))
        text, files = scenario_text(s)
        assert not files
        out.append(RunTask(run_key(code, text), text, code))
    return out


def _check(results: list[dict], n: int) -> None:
    bad = [r.get("error") for r in results if "error" in r]
    assert not bad and len(results) == n, bad[:1]
    _CPU.extend(r["metrics"]["cpu_s"] for r in results)


_CPU: list[float] = []  # the simulations' own CPU time, as each worker measured it (the last block's)


def _sequential(ts: list[RunTask]) -> list[dict]:
    return [run_task(t) for t in ts]


@contextmanager
def _in_process(workers: int) -> Iterator[Run]:
    """One process running the runs one after another (``--workers 1``): a fresh one, as a study's would be.

    Not this process: after the first Dask client its event-loop thread keeps running here and takes
    the GIL from a simulation in the main thread, which a study's own process does not do."""
    with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as one:

        def run(ts: list[RunTask]) -> None:
            _check(one.submit(_sequential, ts).result(), len(ts))

        yield run


@contextmanager
def _pool(workers: int) -> Iterator[Run]:
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:

        def run(ts: list[RunTask]) -> None:
            _check([f.result() for f in as_completed([pool.submit(run_task, t) for t in ts])], len(ts))

        yield run


def _dask(scheduler: str | None) -> Callable[[int], AbstractContextManager[Run]]:
    @contextmanager
    def executor(workers: int) -> Iterator[Run]:
        with dask_client(scheduler, workers) as (client, _):

            def run(ts: list[RunTask]) -> None:
                results: list[dict] = []
                run_on_client(client, ts, results.append)
                _check(results, len(ts))

            yield run

    return executor


def _tree(extra: tuple[int, ...]) -> dict[int, float]:
    """CPU seconds so far of this process, its descendants (pool or local-cluster workers) and ``extra`` pids."""
    parent: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (stat := proc_stat(int(entry))) is not None:
            parent[int(entry)] = int(stat[1][1])
    pids, todo = set(extra), [os.getpid()]
    while todo:
        pid = todo.pop()
        pids.add(pid)
        todo += [c for c, pp in parent.items() if pp == pid and c not in pids]
    return {pid: s for pid in pids if (s := cpu_seconds(pid)) is not None}


def _cpu_between(before: dict[int, float], after: dict[int, float]) -> float:
    return sum(s - before.get(pid, 0.0) for pid, s in after.items())


def _measure(
    executor: Callable[[int], AbstractContextManager[Run]], workers: int, work, warm, tiny, pids: tuple[int, ...]
) -> dict[str, float]:
    t0 = time.perf_counter()
    with executor(workers) as run:
        run(warm)
        c1, t1 = _tree(pids), time.perf_counter()
        _CPU.clear()
        run(work)
        sim = statistics.median(_CPU)
        c2, t2 = _tree(pids), time.perf_counter()
        run(tiny)
        c3, t3 = _tree(pids), time.perf_counter()
    t4 = time.perf_counter()
    return {
        "startup": (t1 - t0) + (t4 - t3),
        "work": t2 - t1,
        "tiny": t3 - t2,
        "sim_cpu": sim,
        "work_cpu": _cpu_between(c1, c2),
        "tiny_cpu": _cpu_between(c2, c3),
    }


def study_executors(
    n_runs: int = 8, duration_s: float = 8.0, repeats: int = 3, tiny: int = 30, worker_counts: tuple[int, ...] = (1, 2)
) -> list[dict]:
    """One row per executor and worker count: runs/s on ``n_runs`` runs of ``duration_s``, start-up, per-task overhead."""
    work = tasks(n_runs, duration_s)
    tiny_runs = tasks(tiny, 0.01, first_seed=1000)
    with ExitStack() as stack:
        started = {w: stack.enter_context(tcp_cluster(w)) for w in worker_counts}
        clusters = {w: c.address for w, c in started.items()}
        cluster_pids = {w: (c.scheduler.pid, *(p.pid for p in c.workers)) for w, c in started.items()}
        kinds: dict[str, Callable[[int], AbstractContextManager[Run]]] = {
            "in process": _in_process,
            "process pool (before)": _pool,
            "dask, local cluster (default)": _dask(None),
        }
        configs = (
            [("in process", 1)]
            + [(k, w) for w in worker_counts for k in list(kinds)[1:]]
            + [("dask, TCP cluster", w) for w in worker_counts]
        )
        walls: dict[tuple[str, int], list[dict[str, float]]] = {c: [] for c in configs}
        for i in range(repeats):
            for name, w in configs:
                print(f"[bench] study: {name}, {w} worker(s), repeat {i + 1}/{repeats}", file=sys.stderr, flush=True)
                executor = _dask(clusters[w]) if name == "dask, TCP cluster" else kinds[name]
                warm = tasks(w, 0.001, first_seed=5000 + 10 * i)  # each worker imports the simulator
                pids = cluster_pids[w] if name == "dask, TCP cluster" else ()
                walls[(name, w)].append(_measure(executor, w, work, warm, tiny_runs, pids))
    med = {c: {k: statistics.median(m[k] for m in ms) for k in ms[0]} for c, ms in walls.items()}
    tiny_in_process = med[("in process", 1)]["tiny_cpu"]  # the near-empty runs themselves, no executor
    pool_rate = {
        w: n_runs / (med[("process pool (before)", w)]["work"] + med[("process pool (before)", w)]["startup"])
        for w in worker_counts
    }
    rows = []
    for (name, w), m in med.items():
        rate = n_runs / (m["work"] + m["startup"])
        rows.append(
            {
                "executor": name,
                "workers": w,
                "runs": n_runs,
                "run_sim_s": duration_s,
                "wall_s": m["work"] + m["startup"],
                "runs_per_s": rate,
                "over_pool": rate / pool_rate.get(w, pool_rate[min(pool_rate)]),
                "startup_s": m["startup"],
                "steady_runs_per_s": n_runs / m["work"],
                "sim_cpu_ms_per_run": m["sim_cpu"] * 1e3,
                "cpu_ms_per_run": m["work_cpu"] / n_runs * 1e3,
                "task_overhead_ms": (m["tiny_cpu"] - tiny_in_process) / tiny * 1e3,
                "task_wall_ms": m["tiny"] * w / tiny * 1e3,
                "repeats": repeats,
            }
        )
    return rows
