"""``wavetele analyze FILE --out DIR``: the metrics and plots of a run, from its recording alone.

The command's description (its ``--help``) and flags: ``analyze_args``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from wavetele.analysis import plots
from wavetele.analysis.recording_plots import delay_figure, loop_timing_figure
from wavetele.analysis.reidentify import ESTIMATORS, compare, reidentify
from wavetele.analysis.runfiles import write_outputs
from wavetele.common.scenario import Scenario, load_scenario
from wavetele.kit.progress import Progress
from wavetele.kit.strict_json import json_safe
from wavetele.recording.reader import Recording
from wavetele.recording.series import DIRECTIONS, clock_shift_ns, observed_delays, station_table, truth_table

__all__ = ["analyze", "loop_stats", "observed_stats", "truth_stats"]


def _pct(v: np.ndarray, unit: float = 1.0) -> dict:
    v = v[np.isfinite(v)]
    if not v.size:
        return {"n": 0, "p50": None, "p95": None, "p99": None, "max": None, "mean": None}
    p50, p95, p99 = np.percentile(v, [50, 95, 99]) * unit
    return {
        "n": int(v.size),
        "p50": float(p50),
        "p95": float(p95),
        "p99": float(p99),
        "max": float(v.max() * unit),
        "mean": float(v.mean() * unit),
    }


def truth_stats(t: dict[str, np.ndarray]) -> dict:
    """One direction of netem's truth: fates, loss over packets (no copy delivered), duplicates, applied delay (s), lateness (µs).

    ``lateness_us_while_sending`` leaves out copies due after the last arrival: those are released while
    the stations close their Zenoh sessions (measured: tens of ms late), to a receiver that has stopped.
    """
    delivered = t["fate"] == "delivered"
    originals = np.unique(t["seq"])
    got = np.unique(t["seq"][delivered])
    ok = delivered & (t["release_ns"] >= 0)
    applied = (t["release_ns"][ok] - t["arrival_ns"][ok]).astype(float)
    late = (t["release_ns"][ok] - t["due_ns"][ok]).astype(float)
    sending = t["due_ns"][ok] <= t["arrival_ns"].max() if ok.any() else np.zeros(0, dtype=bool)
    return {
        "fates": dict(Counter(t["fate"].tolist())),
        "packets": int(originals.size),
        "copies": int(np.sum(t["copy"] > 0)),
        "lost": int(originals.size - got.size),
        "loss_rate": float(1 - got.size / originals.size) if originals.size else 0.0,
        "duplicates_delivered": int(np.sum(delivered & (t["copy"] > 0))),
        "applied_delay_s": _pct(applied, 1e-9),
        "lateness_us": _pct(late, 1e-3),
        "lateness_us_while_sending": _pct(late[sending], 1e-3),
    }


def observed_stats(o: dict[str, np.ndarray]) -> dict:
    """One direction as recorded: loss and delay from sent vs recv matched on seq (send stamp to release time)."""
    sent = dict(zip(o["sent_seq"].tolist(), o["sent_ns"].tolist(), strict=True))
    recv_seq = o["recv_seq"]
    unique = np.unique(recv_seq)
    first: dict[int, int] = {}
    for s, r in zip(recv_seq.tolist(), o["recv_ns"].tolist(), strict=True):
        first.setdefault(s, r)
    delays = np.array([first[s] - sent[s] for s in first if s in sent], dtype=float)
    matched = int(np.isin(unique, o["sent_seq"]).sum())  # only packets seen on both sides count in loss and delay
    reordered = int(np.sum(recv_seq[1:] < np.maximum.accumulate(recv_seq)[:-1])) if recv_seq.size > 1 else 0
    return {
        "sent": len(sent),
        "received": int(recv_seq.size),
        "received_unique": int(unique.size),
        "matched": matched,
        "unmatched_received": int(unique.size - matched),  # received, but no record of their sending
        "lost_or_in_flight": int(len(sent) - matched),
        "loss_rate": float(1 - matched / len(sent)) if sent else 0.0,
        "duplicates": int(recv_seq.size - unique.size),
        "reordered": reordered,
        "delay_s": _pct(delays, 1e-9),
    }


def loop_stats(table: dict[str, np.ndarray]) -> tuple[dict, dict[str, np.ndarray]]:
    """p50/p99/max of every ``*_us`` loop statistic and of the tick interval (µs), and the raw columns for the histograms."""
    cols = {name: np.asarray(v, dtype=float) for name, v in table.items() if name.endswith("_us")}
    if table["t_ns"].size > 1:
        cols["tick_interval_us"] = np.diff(table["t_ns"]).astype(float) / 1e3
    return {name: _pct(v) for name, v in cols.items()}, cols


def analyze(
    path: str | Path,
    out: str | Path,
    *,
    scenario: Scenario | None = None,
    estimators: tuple[str, ...] = ESTIMATORS,
    progress: Progress | None = None,
) -> dict:
    """Write the outputs of one recording into ``out``; returns the metrics."""
    rec = Recording(path)
    out = Path(out)
    sc = scenario or rec.scenario() or Scenario()
    series = rec.series()
    tables = {role: station_table(rec, role) for role in ("master", "slave")}
    truth = truth_table(rec)
    packets: dict[str, dict] = {}
    scatter: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    t0 = int(tables["master"]["t_ns"][0])
    for d, name in DIRECTIONS.items():
        entry: dict = {}
        if d in truth:
            t = truth[d]
            entry["truth"] = truth_stats(t)
            ok = (t["fate"] == "delivered") & (t["release_ns"] >= 0)
            scatter[d] = ((t["arrival_ns"][ok] - t0) / 1e9, (t["release_ns"][ok] - t["arrival_ns"][ok]) / 1e9)
        obs = observed_delays(rec, d)
        if obs is not None:
            entry["observed"] = observed_stats(obs)
        packets[name] = entry
    loop, loop_cols = {}, {}
    for role, table in tables.items():
        loop[role], loop_cols[role] = loop_stats(table)
    estimates = reidentify(rec, sc, estimators, progress=progress)
    reid, resampled = compare(estimates, series, t0, clock_shift_ns(tables["slave"]))
    extra = {
        "source": {
            "file": str(rec.path),
            "session": rec.session,
            "duration_s": rec.duration_s,
            "messages": rec.message_count,
            "scenario": sc.run.name,
            "scenario_from": "argument" if scenario else ("recorded" if "scenario.toml" in rec.attachments else "defaults"),
            "channels": {c.key: c.count for c in rec.channels.values()},
        },
        "packets": packets,
        "loop": loop,
        "reidentification": reid,
    }
    title = f"{sc.run.name} — {sc.control.mode} (recording {rec.path.name})"
    metrics = write_outputs(out, sc, series, extra, title=title)
    plots.save(loop_timing_figure(loop_cols, f"loop timing — {rec.path.name}"), out / "loop_timing.png")
    plots.save(delay_figure(series, resampled, scatter, f"identified vs true delay — {rec.path.name}"), out / "delay.png")
    return metrics


def main(args: argparse.Namespace) -> int:
    out = args.out or Path("out") / f"analyze-{args.file.stem}"
    sc = load_scenario(args.scenario) if args.scenario else None
    progress = Progress(f"analyze {args.file.name}", enabled=not args.quiet)
    metrics = analyze(args.file, out, scenario=sc, estimators=tuple(args.estimators), progress=progress)
    progress.done()
    keys = ("mode", "tracking_rmse", "max_abs_position", "stable", "channel_energy_min", "delay_id_rmse_s", "delay_id_settle_s")
    print(json.dumps({k: json_safe(metrics.get(k)) for k in keys}))
    reid = metrics["reidentification"]
    line = ", ".join(
        f"{n} {v['rmse_s'] * 1e3:.1f} ms" if v["rmse_s"] is not None else f"{n} never locked" for n, v in reid.items()
    )
    print(f"delay identification RMSE: {line}", file=sys.stderr if args.quiet else sys.stdout)
    print(f"wrote {out}/metrics.json, series.npz, overview.png, loop_timing.png, delay.png")
    return 0
