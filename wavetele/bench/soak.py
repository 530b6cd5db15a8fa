"""``wavetele soak``: a long run at 1 kHz with jitter and loss, watching memory, file growth and packet accounting.

The command's description (its ``--help``) and flags: ``soak_args``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import secrets
import statistics
import sys
import time
from pathlib import Path

import zenoh

from wavetele.bench.recording import query_status
from wavetele.common.keys import SessionKeys
from wavetele.common.scenario import scenario_from_dict
from wavetele.kit import strict_json
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.tomlout import dumps
from wavetele.stack.run import READY_TIMEOUT_S, Child, Monitor, RunConfig, free_port, kill_all, start_order, stop_all

__all__ = ["SoakConfig", "run_soak", "soak_scenario"]


def soak_scenario(minutes: float, *, rate_hz: float, delay_ms: float, jitter_ms: float, loss: float, seed: int) -> dict:
    """A 1 kHz run of the default scheme over a jittery, lossy link (both directions), as a scenario table."""
    link = {
        "delay": {"kind": "constant", "value_s": delay_ms / 1e3},
        "jitter": {"kind": "uniform", "jitter_s": jitter_ms / 1e3},
        "loss": {"kind": "bernoulli", "p": loss},
    }
    return {
        "run": {
            "name": "soak",
            "description": "Soak: memory, file growth and packet accounting over a long run.",
            "duration_s": minutes * 60.0,
            "rate_hz": rate_hz,
            "seed": seed,
        },
        "control": {"mode": "wave-integral-id", "b": 10.0, "impedance_matching": True},
        "master": {"damping_ns_m": 0.5},
        "operator": {"kp_n_m": 50.0, "kd_ns_m": 2.0, "reference": {"kind": "sine", "amplitude_m": 0.05, "period_s": 4.0}},
        "identification": {"window_s": 1.0, "lag_max_s": 1.0},
        "network": {"seed": seed, "forward": link, "backward": link},
    }


def rss_kib(pid: int, field: str = "VmRSS") -> int | None:
    """A resident-size line of ``/proc/<pid>/status`` in KiB: ``VmRSS``, or its parts ``RssAnon``, ``RssFile``."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


_SUMMARY_ROW = re.compile(r"^(forward|backward)\s+(\d+)\s+(.*)$")


def netem_counts(log: Path) -> dict[str, dict[str, int]]:
    """Per direction, the packets and fates of netem's exit summary (``netem summary`` table in its log)."""
    lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    header = next((ln for ln in lines if ln.startswith("direction")), None)
    if header is None:
        return {}
    fates = header.split()[2:]
    fates = fates[: fates.index("applied")] if "applied" in fates else fates
    out = {}
    for ln in lines:
        m = _SUMMARY_ROW.match(ln)
        if m:
            values = m.group(3).split()
            out[m.group(1)] = {"packets": int(m.group(2)), **{f: int(v) for f, v in zip(fates, values, strict=False)}}
    return out


def recorded_counts(path: Path) -> tuple[dict[str, int], dict[str, str]]:
    """Messages per key below the session, from the file's summary only (no message is read), and the recorder's metadata."""
    from mcap.reader import make_reader

    from wavetele.recording.layout import suffix_of

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {suffix_of(summary.channels[cid].topic): n for cid, n in summary.statistics.channel_message_counts.items()}
        meta = {}
        for m in reader.iter_metadata():
            if m.name == "recording":
                meta = dict(m.metadata)
    return counts, meta


class SoakConfig:
    def __init__(self, args: argparse.Namespace):
        self.minutes = args.minutes
        self.out = args.out or Path("recordings") / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"
        self.sample_s = args.sample_s
        self.warmup_s = args.warmup_s if args.warmup_s is not None else min(60.0, 0.2 * args.minutes * 60)
        self.max_growth_mib = args.max_growth_mib
        self.scenario = scenario_from_dict(
            soak_scenario(
                args.minutes,
                rate_hz=args.rate_hz,
                delay_ms=args.delay_ms,
                jitter_ms=args.jitter_ms,
                loss=args.loss,
                seed=args.seed,
            ),
            "soak",
        )
        self.quiet = args.quiet


_WINDOW_S = 120.0


def _growth(samples: list[tuple[float, float]], warmup_s: float) -> dict:
    """End-to-end growth after the warm-up: the median of the last window's samples minus that of the first.

    Windows of up to 2 minutes, because the recorder's size swings with whatever waits in Zenoh and in
    its ring. In soak M (10 min) its per-minute medians stayed within 99.3–104.6 MiB, yet the
    median of three samples at each end read +14.8 MiB. A steady leak still shows almost whole: in a
    10-minute soak the two windows' centres lie 7 minutes apart. Beside it the least-squares trend.
    """
    after = [(t, kib) for t, kib in samples if t >= warmup_s]
    if len(after) < 6:
        return {
            "samples": len(after),
            "start_mib": None,
            "end_mib": None,
            "growth_mib": None,
            "peak_mib": None,
            "trend_mib_per_min": None,
            "window_s": None,
        }
    t0, t1 = after[0][0], after[-1][0]
    window = min(_WINDOW_S, 0.25 * (t1 - t0))
    first = [kib / 1024 for t, kib in after if t <= t0 + window] or [after[0][1] / 1024]
    last = [kib / 1024 for t, kib in after if t >= t1 - window] or [after[-1][1] / 1024]
    start, end = statistics.median(first), statistics.median(last)
    trend = statistics.linear_regression([t for t, _ in after], [kib / 1024 for _, kib in after]).slope * 60.0
    return {
        "samples": len(after),
        "start_mib": start,
        "end_mib": end,
        "growth_mib": end - start,
        "peak_mib": max(kib / 1024 for _, kib in after),
        "trend_mib_per_min": trend,
        "window_s": window,
    }


def run_soak(cfg: SoakConfig) -> tuple[int, dict]:
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    sc_text = dumps(cfg.scenario.to_dict())
    (out / "scenario.toml").write_text(sc_text, encoding="utf-8")
    session = f"soak-{secrets.token_hex(4)}"
    rc = RunConfig(cfg.scenario, out / "scenario.toml", out, session, status=False)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    say = (lambda *a: None) if cfg.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    rss: dict[str, list[tuple[float, int]]] = {}
    sizes: list[tuple[float, int]] = []
    parts: list[dict] = []
    failed: list[str] = []
    with GracefulStop("soak") as stop, zenoh.open(conf) as zs:
        monitor = Monitor(zs, SessionKeys(session))
        start_ns = time.time_ns() + 5_000_000_000
        kids: list[Child] = start_order(rc, endpoint, start_ns)
        stop.before_exit = lambda: kill_all(kids)
        try:
            for k in kids:
                k.start()
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not {k.role for k in kids} <= monitor.alive:
                if time.monotonic() > deadline or any(k.poll() is not None for k in kids) or stop.is_set():
                    failed.append(
                        "not all processes became ready: "
                        + "; ".join(f"{k.role}: {k.why()}" for k in kids if k.poll() is not None)
                    )
                    return 1, {"failed": failed}
                time.sleep(0.02)
            stations = [k for k in kids if k.role in ("master", "slave")]
            next_sample = time.monotonic()
            while any(k.poll() is None for k in stations) and not stop.is_set():
                now = time.monotonic()
                if now >= next_sample:
                    t = (time.time_ns() - start_ns) / 1e9
                    for k in kids:
                        if k.proc is not None and (kib := rss_kib(k.proc.pid)) is not None:
                            rss.setdefault(k.role, []).append((t, kib))
                    with contextlib.suppress(OSError):
                        sizes.append((t, (out / "run.mcap").stat().st_size))
                    recorder = next((k.proc.pid for k in kids if k.role == "record" and k.proc is not None), None)
                    if recorder is not None and (status := query_status(zs, session)) is not None:
                        parts.append(_recorder_parts(t, status, recorder))
                    if rss:
                        say(
                            f"soak: t={t:6.0f} s  "
                            + "  ".join(f"{r} {v[-1][1] / 1024:.1f} MiB" for r, v in rss.items())
                            + (f"  file {sizes[-1][1] / 2**20:.1f} MiB" if sizes else "")
                        )
                    next_sample = now + cfg.sample_s
                for k in kids:
                    if k.poll() is not None and k.exit_code != 0 and not any(f.startswith(k.role) for f in failed):
                        failed.append(f"{k.role} died mid-run: {k.why()}")
                time.sleep(0.2)
        finally:
            stop_all(kids)
            monitor.close()
    return _report(cfg, out, rss, sizes, parts, failed, stopped=stop.signal_name)


def _recorder_parts(t: float, status: dict, pid: int) -> dict:
    """One sample of where the recorder's memory is: anonymous and file-backed pages, its backlog, Python's blocks, the
    C heap's use and free space (bytes; file-backed pages grow as code runs for the first time, which no trim undoes)."""
    heap = status.get("memory", {}).get("c_heap") or {}
    return {
        "t_s": round(t, 1),
        "rss_anon": (rss_kib(pid, "RssAnon") or 0) * 1024,
        "rss_file": (rss_kib(pid, "RssFile") or 0) * 1024,
        "queued": status.get("queued"),
        "high_water": status.get("high_water"),
        "python_blocks": status.get("memory", {}).get("python_blocks"),
        "heap_in_use": heap.get("in_use"),
        "heap_free": heap.get("free"),
        "heap_mmapped": heap.get("mmapped"),
    }


def _parts_growth(parts: list[dict], warmup_s: float) -> dict:
    """Growth after the warm-up of each C-heap part (MiB) and of Python's block count, as ``_growth`` measures it."""
    out = {
        name: _growth([(p["t_s"], p[name] / 1024) for p in parts if p.get(name) is not None], warmup_s)
        for name in ("rss_anon", "rss_file", "heap_in_use", "heap_free", "heap_mmapped")
    }
    blocks = _growth([(p["t_s"], p["python_blocks"] * 1024) for p in parts if p.get("python_blocks") is not None], warmup_s)
    out["python_blocks_growth"] = blocks["growth_mib"]  # blocks, not MiB: the same windows over a count
    out["queue_high_water"] = max((p["high_water"] or 0 for p in parts), default=None)
    return out


def _report(
    cfg: SoakConfig, out: Path, rss: dict, sizes: list, parts: list[dict], failed: list[str], *, stopped: str
) -> tuple[int, dict]:
    with (out / "rss.csv").open("w", encoding="utf-8") as f:
        f.write("t_s,role,rss_kib\n")
        for role, samples in rss.items():
            for t, kib in samples:
                f.write(f"{t:.1f},{role},{kib}\n")
    if parts:
        with (out / "recorder.csv").open("w", encoding="utf-8") as f:
            f.write(",".join(parts[0]) + "\n")
            f.writelines(",".join("" if v is None else str(v) for v in p.values()) + "\n" for p in parts)
    memory = {role: _growth(samples, cfg.warmup_s) for role, samples in rss.items()}
    problems = list(failed)
    for role, g in memory.items():
        if g["growth_mib"] is None:
            problems.append(f"{role}: too few memory samples after the warm-up")
        elif g["growth_mib"] > cfg.max_growth_mib:
            problems.append(f"{role}: memory grew {g['growth_mib']:.1f} MiB after the warm-up (bound {cfg.max_growth_mib} MiB)")
    size = (out / "run.mcap").stat().st_size if (out / "run.mcap").exists() else 0
    span = sizes[-1][0] - sizes[0][0] if len(sizes) > 1 else 0.0
    growth = {
        "final_mib": size / 2**20,
        "mib_per_min": ((sizes[-1][1] - sizes[0][1]) / 2**20) / (span / 60) if span > 0 else None,
    }
    counts, meta = recorded_counts(out / "run.mcap")
    netem = netem_counts(out / "logs" / "netem.log")
    summaries = {
        r: json.loads((out / f"{r}.summary.json").read_text())
        for r in ("master", "slave")
        if (out / f"{r}.summary.json").exists()
    }
    checks = []
    for role, key, direction in (("master", "m2s", "forward"), ("slave", "s2m", "backward")):
        sent = summaries.get(role, {}).get("sent")
        fates = netem.get(direction, {})
        checks.append((f"{role} sent = recorded {key}/sent", sent, counts.get(f"{key}/sent")))
        checks.append((f"netem {direction} arrivals = {role} sent", fates.get("packets"), sent))
        checks.append((f"netem {direction} delivered = recorded {key}/recv", fates.get("delivered"), counts.get(f"{key}/recv")))
    checks.append(("recorder queue drops = 0", int(meta.get("dropped_queue_full", -1)), 0))
    accounting = [{"check": name, "left": a, "right": b, "ok": a is not None and a == b} for name, a, b in checks]
    problems += [f"{c['check']}: {c['left']} ≠ {c['right']}" for c in accounting if not c["ok"]]
    lost_in_netem = {d: {k: v for k, v in f.items() if k not in ("packets", "delivered") and v} for d, f in netem.items()}
    result = {
        "minutes": cfg.minutes,
        "stopped_by": stopped or "end",
        "warmup_s": cfg.warmup_s,
        "memory": memory,
        "max_growth_mib": cfg.max_growth_mib,
        "file": growth,
        "recorder_parts": _parts_growth(parts, cfg.warmup_s),
        "recorded": counts,
        "netem": netem,
        "netem_dropped": lost_in_netem,
        "accounting": accounting,
        "loops": {r: s.get("loop") for r, s in summaries.items()},
        "problems": problems,
    }
    (out / "soak.json").write_text(strict_json.dumps(result), encoding="utf-8")
    if not cfg.quiet:
        print(format_report(result))
    return (1 if problems else 0), result


def format_report(r: dict) -> str:
    lines = [
        f"soak: {r['minutes']:g} min, warm-up {r['warmup_s']:.0f} s, stopped by {r['stopped_by']}",
        f"{'process':<8}{'start MiB':>11}{'end MiB':>10}{'growth MiB':>12}{'peak MiB':>10}{'trend MiB/min':>15}",
    ]
    for role, g in r["memory"].items():
        if g["growth_mib"] is None:
            lines.append(f"{role:<8}{'(too few samples)':>43}")
        else:
            lines.append(
                f"{role:<8}{g['start_mib']:>11.1f}{g['end_mib']:>10.1f}{g['growth_mib']:>+12.2f}{g['peak_mib']:>10.1f}"
                f"{g['trend_mib_per_min']:>+15.2f}"
            )
    parts = r.get("recorder_parts") or {}
    heap = ("rss_anon", "rss_file", "heap_in_use", "heap_free", "heap_mmapped")
    if parts.get("python_blocks_growth") is not None and all(parts[k]["growth_mib"] is not None for k in heap):
        lines.append(
            "recorder after the warm-up: anonymous {:+.2f} MiB, file-backed {:+.2f}; C heap in use {:+.2f}, "
            "free {:+.2f}, mmapped {:+.2f}; ".format(*(parts[k]["growth_mib"] for k in heap))
            + f"Python blocks {parts['python_blocks_growth']:+.0f}; "
            f"queue high water {parts['queue_high_water']}"
        )
    f = r["file"]
    lines.append(f"run.mcap: {f['final_mib']:.1f} MiB" + (f", {f['mib_per_min']:.2f} MiB/min" if f["mib_per_min"] else ""))
    lines.append(f"netem dropped (not the recorder's): {r['netem_dropped']}")
    for c in r["accounting"]:
        lines.append(f"  {'ok ' if c['ok'] else 'BAD'} {c['check']}: {c['left']} / {c['right']}")
    lines.append("soak: " + ("PASS" if not r["problems"] else "FAIL: " + "; ".join(r["problems"])))
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from wavetele.common.config import ConfigError

    if args.minutes <= 0:
        raise ConfigError("--minutes", str(args.minutes), "must be positive")
    if args.sample_s <= 0:
        raise ConfigError("--sample-s", str(args.sample_s), "must be positive")
    code, _ = run_soak(SoakConfig(args))
    return code
