"""``wavetele bench``: the performance claims, measured side by side in one run.

The command's description (its ``--help``) and flags: ``command_args``.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from wavetele.bench.command_args import SECTIONS
from wavetele.common.identification import IdentificationConfig, make_estimator
from wavetele.common.identification.correlation import CorrelationEstimator
from wavetele.common.identification.gcc_phat import cross_correlation_fft
from wavetele.common.packets import M2S, MAX_PACKET_BYTES, WavePacket, decode, encode
from wavetele.common.scenario import load_scenario
from wavetele.common.station import Station
from wavetele.kit import strict_json
from wavetele.master.station import MasterStation
from wavetele.sim.lockstep import simulate
from wavetele.slave.station import SlaveStation

__all__ = ["bench_identification", "bench_identification_dof", "bench_packets", "bench_simulator"]


def _median_per_call(fn: Callable[[], None], calls: int, repeats: int) -> float:
    """Median over ``repeats`` blocks of the mean time per call, in µs."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(out)


def bench_identification(lags: tuple[int, ...] = (1000, 4000, 8000), window: int = 2000) -> list[dict]:
    """Per-tick cost at 1 kHz, decimation 1: the recursive update, a naive full re-correlation, FFT."""
    rows = [_identification_row(n_lags, window) for n_lags in lags]
    for r in rows:
        r["naive_over_recursive"] = r["naive_full_recorrelation_us_per_tick"] / r["recursive_us_per_tick"]
        r["fft_over_recursive"] = r["fft_recorrelation_us_per_tick"] / r["recursive_us_per_tick"]
    return rows


def _identification_row(n_lags: int, window: int) -> dict:
    cfg = IdentificationConfig(
        window_s=window / 1000, lag_min_s=0.0, lag_max_s=(n_lags - 1) / 1000, decimation=1, update_every=10**9
    )
    est = CorrelationEstimator(cfg, 0.001)
    delay = n_lags // 2
    x = np.random.default_rng(0).normal(size=200_000)
    state = {"j": 0}

    def tick() -> None:
        j = state["j"]
        if j >= delay:
            est.on_packet(j - delay, x[j - delay], 0.0)
        est.on_tick(j, x[j - delay] if j >= delay else 0.0)
        state["j"] = j + 1

    for _ in range(n_lags + window + 100):  # fill the rings first
        tick()
    recursive = _median_per_call(tick, 2000, 7)
    pick = _median_per_call(est.normalised, 50, 5)
    j = state["j"]
    x1, x2 = x[j - window - n_lags : j], x[j - window : j]
    naive = _median_per_call(lambda: np.lib.stride_tricks.sliding_window_view(x1, window)[:n_lags] @ x2, 3, 5)
    fft = _median_per_call(lambda: cross_correlation_fft(x1, x2, n_lags), 20, 5)
    return {
        "lags": n_lags,
        "window": window,
        "recursive_us_per_tick": recursive,
        "peak_pick_us": pick,
        "peak_pick_every_10_ticks_us_per_tick": pick / 10,
        "naive_full_recorrelation_us_per_tick": naive,
        "fft_recorrelation_us_per_tick": fft,
    }


def bench_identification_dof(
    scenario: str = "paper-fig9",
    dofs: tuple[int, ...] = (1, 7),
    estimators: tuple[str, ...] = ("correlation", "correlation-plus", "gcc-phat"),
    ticks: int = 2000,
    repeats: int = 7,
) -> list[dict]:
    """Per-tick cost at the scenario's rate and identification settings (its decimation, window,
    lags, peak-pick interval), 1 joint beside 7: everything an estimator does per tick, packets,
    samples and peak picks, amortised over blocks of ``ticks`` (median of ``repeats`` blocks).

    One row per estimator and DOF, measured one after another in this run: the ratio ``dof_over_1``
    compares within a run only."""
    sc = load_scenario(scenario)
    rows = []
    for name in estimators:
        base_us = None
        for dof in dofs:
            cfg = replace(sc.identification, estimator=name)
            us, n_lags = _identification_dof_cost(cfg, sc.dt, dof, ticks, repeats)
            base_us = us if base_us is None else base_us
            rows.append(
                {
                    "scenario": scenario,
                    "estimator": name,
                    "dof": dof,
                    "decimation": cfg.decimation,
                    "lags": n_lags,
                    "update_every": cfg.update_every,
                    "us_per_tick": us,
                    "dof_over_1": us / base_us,
                }
            )
    return rows


def _identification_dof_cost(cfg: IdentificationConfig, dt: float, dof: int, ticks: int, repeats: int) -> tuple[float, int]:
    est = make_estimator(cfg, dt, dof)
    assert est is not None
    rng = np.random.default_rng(0)
    fill = (round(cfg.lag_max_s / dt) + round(max(cfg.window_s, 7 * cfg.forget_s) / dt)) + 100
    n = fill + ticks * repeats + 10
    chips = np.repeat(rng.normal(size=(n // 20 + 1, dof)), 20, axis=0)[:n]  # 20 ms chips: broadband, excited
    values: list = chips[:, 0].tolist() if dof == 1 else list(chips)  # floats for 1 DOF, as the port feeds them
    delay = round(0.5 * cfg.lag_max_s / dt)
    zero = 0.0 if dof == 1 else np.zeros(dof)
    state = {"j": 0}

    def tick() -> None:
        j = state["j"]
        k = j - delay
        if k >= 0:
            est.on_packet(k, values[k], delay * dt)
        est.on_tick(j, values[k] if k >= 0 else zero)
        state["j"] = j + 1

    for _ in range(fill):
        tick()
    us = _median_per_call(tick, ticks, repeats)
    return us, getattr(est, "n_lags", 0)


class _SharedCodeMaster(MasterStation):
    """The master running ``Station``'s per-tick code itself, not its own copy (see ``own_code``)."""

    __slots__ = ()
    step = Station.step
    _row = Station._row


class _SharedCodeSlave(SlaveStation):
    """The slave running ``Station``'s per-tick code itself, not its own copy (see ``own_code``)."""

    __slots__ = ()
    step = Station.step
    _row = Station._row


def bench_simulator(
    scenarios: tuple[str, ...] = ("paper-fig9", "paper-fig4"), repeats: int = 3, dofs: tuple[int, ...] = (1, 7)
) -> list[dict]:
    """60 s, 1 kHz runs at each DOF (``run.dof``, the scenario's one reference on every joint): wall
    time and speed as a multiple of real time (median of repeats); ``dof_over_1`` is the step's cost
    against the same scenario's 1-DOF run (issue 18: at most 2× at 7 DOF): the DOFs run interleaved,
    one run each per repeat, and the ratio is the median of each repeat's ratio (its range beside it),
    so a change in the machine's load between rows does not land in the ratio.

    A last row runs the first scenario again, at 1 DOF, with stations that share ``Station``'s
    per-tick code instead of binding their own copies (``own_code``): what the copies are kept for."""
    rows = []
    for name in scenarios:
        runs: dict[int, list[tuple[float, float]]] = {dof: [] for dof in dofs}
        for _ in range(repeats):
            for dof in dofs:
                runs[dof].append(_timed_run(name, None, dof))
        for dof in dofs:
            row = _simulator_row(name, "own code", dof, runs[dof])
            if dofs[0] == 1:
                ratios = [c / c1 for (_, c), (_, c1) in zip(runs[dof], runs[1], strict=True)]
                row["dof_over_1"] = statistics.median(ratios)
                row["dof_over_1_range"] = f"{min(ratios):.2f}–{max(ratios):.2f}"
            rows.append(row)
    shared = [_timed_run(scenarios[0], (_SharedCodeMaster, _SharedCodeSlave), 1) for _ in range(repeats)]
    rows.append(_simulator_row(scenarios[0], "shared code", 1, shared))
    return rows


def bench_packets(dofs: tuple[int, ...] = (1, 7), calls: int = 20_000, repeats: int = 5) -> list[dict]:
    """A wave packet's bytes on the wire and the codec's cost per packet (median of blocks), at each DOF:
    what a station pays each tick to put its packet and to take its peer's (``decode`` checks every
    fixed byte and range, as the stations' receive path does)."""
    rows = []
    for dof in dofs:
        rng = np.random.default_rng(dof)
        w, big_w = (float(x) for x in rng.normal(size=2)) if dof == 1 else (rng.normal(size=dof), rng.normal(size=dof))
        p = WavePacket("bench-session", M2S, 7, 12_345, 12_345, 1_700_000_000_000_000_000, w, big_w, 1.5, 2.5, 0.5, 0)
        data = encode(p)
        back = decode(data, session=p.session, direction=p.direction, dof=dof).packet
        assert back is not None and back.seq == p.seq  # the layout reads its own bytes (not the map fallback)
        rows.append(
            {
                "dof": dof,
                "bytes": len(data),
                "limit_bytes": MAX_PACKET_BYTES,
                "encode_us": _median_per_call(lambda p=p: encode(p), calls, repeats),
                "decode_us": _median_per_call(
                    lambda d=data, n=dof: decode(d, session="bench-session", direction=M2S, dof=n), calls, repeats
                ),
            }
        )
    return rows


def _timed_run(name: str, classes: tuple[type[MasterStation], type[SlaveStation]] | None, dof: int) -> tuple[float, float]:
    """One 60 s run of a shipped scenario at ``dof``: (wall, CPU) seconds."""
    sc = load_scenario(name)
    sc = replace(sc, run=replace(sc.run, duration_s=60.0, dof=dof))
    t0, c0 = time.perf_counter(), time.process_time()
    simulate(sc, stations=classes)
    return time.perf_counter() - t0, time.process_time() - c0


def _simulator_row(name: str, stations: str, dof: int, runs: list[tuple[float, float]]) -> dict:
    wall = statistics.median(w for w, _ in runs)
    return {
        "scenario": name,
        "mode": load_scenario(name).control.mode,
        "dof": dof,
        "stations": stations,
        "sim_s": 60.0,
        "wall_s": wall,
        "x_realtime": 60.0 / wall,
        "us_per_tick": wall / 60_000 * 1e6,
        # CPU time: less disturbed than wall time by the other processes of a shared machine
        "cpu_us_per_tick": statistics.median(c for _, c in runs) / 60_000 * 1e6,
    }


def _cell(value: object, fmt: str) -> str:
    if value is None:
        return "–"  # not measured for this row
    return format(value, fmt) if isinstance(value, int | float) and not isinstance(value, bool) else str(value)


def _table(title: str, columns: list[tuple[str, str, str]], rows: list[dict]) -> str:
    head = " | ".join(h for _, h, _ in columns)
    lines = [f"\n{title}", head, "-" * len(head)]
    for r in rows:
        lines.append(" | ".join(_cell(r.get(k), f) for k, _, f in columns))
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    chosen = [s for s in (args.only or SECTIONS) if s not in args.skip]
    results: dict = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": _cpus()},
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    for section in chosen:
        print(f"[bench] {section} …", file=sys.stderr, flush=True)
        out = _RUNNERS[section](args)
        for name, rows in (out if isinstance(out, dict) else {section: out}).items():
            results[name] = rows
            print(_table(*_LAYOUT[name], rows) if name in _LAYOUT else strict_json.dumps(rows, indent=1).rstrip())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(strict_json.dumps(results, indent=1), encoding="utf-8")
    print(f"\nwrote {args.out}")
    return 0


def _cpus() -> int:
    import os

    return os.cpu_count() or 1


def _writer(args: argparse.Namespace) -> list[dict]:
    from wavetele.bench.recording import writer_cost

    return writer_cost()


def _recorder(args: argparse.Namespace) -> list[dict]:
    from wavetele.bench.recording import recorder_throughput

    return recorder_throughput(seconds=3.0)["rows"]


def _replay(args: argparse.Namespace) -> list[dict]:
    from wavetele.bench.recording import replay_timing

    return [replay_timing(seconds=min(args.seconds, 10.0))]


def _loops(args: argparse.Namespace) -> dict[str, list[dict]]:
    """Two tables from the same runs: the loops, and netem's release lateness beside them."""
    from wavetele.bench.stack import loop_lateness

    loops, release = loop_lateness(args.seconds)
    return {"loops": loops, "netem-in-stack": release}


def _netem(args: argparse.Namespace) -> list[dict]:
    from wavetele.bench.netem import release_lateness

    r = release_lateness(seconds=min(args.seconds, 10.0))
    return [
        {
            "direction": d,
            "released": r[d]["released"],
            "p50_us": r[d]["lateness_us"]["p50"],
            "p99_us": r[d]["lateness_us"]["p99"],
            "max_us": r[d]["lateness_us"]["max"],
            "model_us_p50": r[d]["model_us_in_proxy"].get("p50"),
            "model_admit_us_offline": r["model_admit_us_offline"],
        }
        for d in ("forward", "backward")
    ]


def _stack(args: argparse.Namespace) -> list[dict]:
    """The live stack's CPU against the transport's floor and the floor of its shape: idle, idle with the live view,
    beside two CPU hogs (and an older tree's, if given), in ``--stack-rounds`` interleaved rounds."""
    from functools import partial

    from wavetele.bench.floor import floor, rounds_summary, stack

    cases = {"floor": partial(floor, args.seconds), "floor, the shape": partial(floor, args.seconds, shape=True)}
    for prefix, tree in [("stack", None), *([("old tree", args.old_tree)] if args.old_tree else [])]:
        # the live view's row: the same run with `--view` (no client connected), so its CPU shows beside the rest
        for hogs, what, view in ((0, "idle", False), (0, "idle, --view", True), (2, "2 hogs", False)):
            if view and tree is not None:
                continue  # an older tree may have no live view
            cases[f"{prefix}, {what}"] = partial(stack, args.seconds, hogs=hogs, tree=tree, view=view)
    rounds = []
    for i in range(args.stack_rounds):
        done = {}
        for name, run in cases.items():
            print(f"[bench] stack: round {i + 1} of {args.stack_rounds}, {name} …", file=sys.stderr, flush=True)
            done[name] = run()
        rounds.append(done)
    return rounds_summary(rounds)


def _study(args: argparse.Namespace) -> list[dict]:
    from wavetele.bench.study import study_executors

    return study_executors(
        n_runs=args.study_runs,
        duration_s=args.study_run_s,
        repeats=args.study_repeats,
        worker_counts=tuple(args.study_workers),
    )


def _latency(args: argparse.Namespace) -> list[dict]:
    from wavetele.bench.stack import one_way_latency

    return one_way_latency(min(args.seconds, 10.0))


_RUNNERS: dict[str, Callable[[argparse.Namespace], list[dict] | dict[str, list[dict]]]] = {
    "id": lambda a: {"id": bench_identification(), "id-dof": bench_identification_dof()},
    "sim": lambda a: {"sim": bench_simulator(), "packets": bench_packets()},
    "stack": _stack,
    "loops": _loops,
    "latency": _latency,
    "netem": _netem,
    "writer": _writer,
    "recorder": _recorder,
    "replay": _replay,
    "study": _study,
}
_RELEASE = [
    ("direction", "direction", "s"),
    ("n", "packets", "d"),
    ("p50_us", "p50", ".0f"),
    ("p99_us", "p99", ".0f"),
    ("max_us", "max", ".0f"),
]
_LAYOUT = {
    "netem-in-stack": (
        "netem release lateness (actual − due, µs) with master, slave and recorder running",
        [_RELEASE[0], ("part", "part", "s"), *_RELEASE[1:]],
    ),
    "netem": (
        "netem alone, 1 kHz per direction: release lateness (µs) and model cost per packet (µs)",
        [
            *_RELEASE[:1],
            ("released", "packets", "d"),
            *_RELEASE[2:],
            ("model_us_p50", "model p50", ".1f"),
            ("model_admit_us_offline", "admit offline", ".1f"),
        ],
    ),
    "id": (
        "Delay identification, cost per tick at 1 kHz (µs, median)",
        [
            ("lags", "lags", "d"),
            ("recursive_us_per_tick", "recursive O(L)", ".1f"),
            ("peak_pick_every_10_ticks_us_per_tick", "+peak pick/10", ".1f"),
            ("fft_recorrelation_us_per_tick", "FFT re-corr.", ".1f"),
            ("naive_full_recorrelation_us_per_tick", "naive re-corr.", ".0f"),
            ("fft_over_recursive", "FFT/rec.", ".1f"),
            ("naive_over_recursive", "naive/rec.", ".0f"),
        ],
    ),
    "id-dof": (
        "Delay identification at the scenario's settings, 1 joint beside 7: µs per tick at its rate (median, amortised)",
        [
            ("scenario", "scenario", "s"),
            ("estimator", "estimator", "s"),
            ("dof", "DOF", "d"),
            ("decimation", "decimation", "d"),
            ("lags", "lags", "d"),
            ("us_per_tick", "µs/tick", ".2f"),
            ("dof_over_1", "× 1 DOF", ".2f"),
        ],
    ),
    "writer": (
        "Recorder writer thread, in-process, 1 kHz-like mix: µs per message (median of 3, alternating)",
        [("step", "step", "s"), ("us_per_msg", "µs/msg", ".2f"), ("over_chunked_writer", "× ChunkedWriter", ".1f")],
    ),
    "recorder": (
        "Recorder throughput: offered wave packets per second, one publisher process",
        [
            ("offered_msgs_per_s", "offered/s", ".0f"),
            ("published_msgs_per_s", "published/s", ".0f"),
            ("written_wave", "written", "d"),
            ("dropped_queue_full", "queue drops", "d"),
            ("queue_high_water", "queue high water", "d"),
            ("cpu_us_per_msg", "CPU µs/msg", ".1f"),
            ("complete", "complete", "s"),
        ],
    ),
    "replay": (
        "Replay timing error (actual − intended publish time, µs)",
        [
            ("rate", "rate", ".1f"),
            ("messages", "messages", "d"),
            ("achieved_msgs_per_s", "achieved/s", ".0f"),
            ("error_us_p50", "p50", ".0f"),
            ("error_us_p99", "p99", ".0f"),
            ("error_us_max", "max", ".0f"),
        ],
    ),
    "study": (
        "Study executors: the same runs (paper-fig9 at 1 kHz), medians; startup = start, warm-up and shutdown",
        [
            ("executor", "executor", "s"),
            ("workers", "workers", "d"),
            ("runs", "runs", "d"),
            ("run_sim_s", "run [s]", "g"),
            ("wall_s", "wall [s]", ".2f"),
            ("runs_per_s", "runs/s", ".2f"),
            ("over_pool", "× pool", ".2f"),
            ("startup_s", "startup [s]", ".2f"),
            ("steady_runs_per_s", "runs/s after startup", ".2f"),
            ("sim_cpu_ms_per_run", "sim CPU/run [ms]", ".0f"),
            ("cpu_ms_per_run", "CPU/run, all processes [ms]", ".0f"),
            ("task_overhead_ms", "overhead CPU/task [ms]", ".1f"),
            ("task_wall_ms", "task wall [ms]", ".1f"),
        ],
    ),
    "sim": (
        "Lockstep simulator, 60 s at 1 kHz",
        [
            ("scenario", "scenario", "s"),
            ("mode", "mode", "s"),
            ("dof", "DOF", "d"),
            ("stations", "stations", "s"),
            ("wall_s", "wall [s]", ".2f"),
            ("x_realtime", "× real time", ".1f"),
            ("us_per_tick", "µs/tick", ".1f"),
            ("cpu_us_per_tick", "CPU µs/tick", ".1f"),
            ("dof_over_1", "CPU × 1 DOF", ".2f"),
            ("dof_over_1_range", "range", "s"),
        ],
    ),
    "packets": (
        "Wave packets: bytes on the wire (fixed layout; limit 2048) and codec cost per packet (µs, median)",
        [
            ("dof", "DOF", "d"),
            ("bytes", "bytes", "d"),
            ("encode_us", "encode µs", ".2f"),
            ("decode_us", "decode µs", ".2f"),
        ],
    ),
    "stack": (
        "The live stack (paper-fig9) against the transport floor (3 bare processes, the same packets) and the floor of "
        "the stack's shape (the same, with the probe, the recorder and timed releases): cores from /proc",
        [
            ("case", "case", "s"),
            ("total", "cores", ".2f"),
            ("ratio", "× floor", ".2f"),
            ("ratios", "× floor, rounds", "s"),
            ("procs", "per process", "s"),
            ("missing", "records missing", "s"),
            ("p99", "station p99 vs probe", "s"),
            ("late", "late share vs probe", "s"),
            ("body", "tick body p50 µs", "s"),
            ("ticks", "packets sent m s", "s"),
        ],
    ),
    "loops": (
        "Loop timing at 1 kHz, 4 processes on 2 cores (µs; late = later than one period)",
        [
            ("case", "case", "s"),
            ("role", "role", "s"),
            ("lateness_us_p50", "p50", ".1f"),
            ("lateness_us_p99", "p99", ".0f"),
            ("lateness_us_max", "max", ".0f"),
            ("missed_share", "late > period", ".3%"),
            ("body_us_p50", "body p50", ".0f"),
            ("body_us_p99", "body p99", ".0f"),
            ("scheduling", "scheduling", "s"),
        ],
    ),
    "latency": (
        "One-way latency master → slave (µs)",
        [
            ("path", "path", "s"),
            ("n", "n", "d"),
            ("p50_us", "p50", ".0f"),
            ("p99_us", "p99", ".0f"),
            ("max_us", "max", ".0f"),
            ("ratio_p50", "stack/raw p50", ".2f"),
            ("ratio_p99", "stack/raw p99", ".2f"),
        ],
    ),
}
