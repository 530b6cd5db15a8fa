"""``wavetele run``: the main job — recorder, netem, slave and master as separate OS processes.

The command's description (its ``--help``) and flags: ``run_args``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import msgpack
import zenoh
from zenoh.handlers import RingChannel

from wavetele.analysis.runfiles import headline_json
from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.common.scenario import Scenario, scenario_from_args, scenario_path
from wavetele.kit import strict_json
from wavetele.kit.cpu import CpuMeter, steady_window
from wavetele.kit.logs import PLAIN, STDOUT, current, publish_logs
from wavetele.kit.progress import Progress
from wavetele.kit.shutdown import PARENT_PID_ENV, GracefulStop
from wavetele.kit.tomlout import dumps
from wavetele.kit.zenoh_session import apply_queues
from wavetele.netem.tc_words import apply_impairment_args, clauses_of

log = logging.getLogger(__name__)  # through wavetele.kit.logs: queued, written by its own thread

__all__ = ["RunConfig", "free_port", "probe_argv", "recorder_argv", "run"]

READY_TIMEOUT_S = 20.0
# the probe ticks half a period after the stations: on the same deadlines it queued behind them (three SCHED_FIFO loops
# waking at once on two cores) and measured the stack, not the machine — measured side by side, short-delay 20 s under
# load, its share of ticks later than 200 µs 6–42 % in phase against 0.4–4 % half a period off, the stations' alike
PROBE_PHASE = 0.5
RECORDER_BELOW = 5  # the recorder's SCHED_FIFO priority this far below the loops' (10 → 5): above any CPU hog
STOP_TIMEOUT_S = 10.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class RunConfig:
    scenario: Scenario
    scenario_path: Path
    out: Path
    session: str
    netem: bool = True
    record: bool = True
    status: bool = True
    rt_priority: int = 10  # SCHED_FIFO for the loops and netem's release thread where permitted (0: off)
    probe: bool = True  # a bare probe loop beside the stations: the yardstick of their timing (``wavetele.kit.probe``)
    view_port: int | None = None  # serve the live view (``wavetele view``) on 127.0.0.1:PORT (0: a free one); None: no view
    extra_args: dict[str, list[str]] = field(default_factory=dict)  # role → extra CLI flags (tests)
    verbose: int = 0  # -v given to run: each wavetele child gets as many (debug records in the recording too)


@dataclass
class Child:
    role: str
    argv: list[str]
    log: Path
    proc: subprocess.Popen | None = None
    exit_code: int | None = None

    def start(self) -> None:
        self.log.parent.mkdir(parents=True, exist_ok=True)
        with self.log.open("wb") as fh:
            env = {**os.environ, PARENT_PID_ENV: str(os.getpid())}  # each child stops if this process dies (kill -9)
            self.proc = subprocess.Popen(self.argv, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, env=env)

    def poll(self) -> int | None:
        if self.proc is not None and self.exit_code is None:
            self.exit_code = self.proc.poll()
        return self.exit_code

    def signal(self, sig: int) -> None:
        if self.proc is not None and self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)

    def wait(self, timeout: float) -> int | None:
        if self.proc is None:
            return None
        try:
            self.exit_code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.exit_code = self.proc.wait(timeout=5)
        return self.exit_code

    def why(self) -> str:
        code = self.exit_code
        text = f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
        tail = self.log.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-5:] if self.log.exists() else []
        return text + ("; last output:\n    " + "\n    ".join(tail) if tail else "")


def _cli() -> list[str]:
    return [sys.executable, "-m", "wavetele.cli"]


def recorder_argv(out: Path, loop_priority: int, zflags: list[str]) -> list[str]:
    """``wavetele record`` as a run starts it: to ``out``, ``RECORDER_BELOW`` under the loops' SCHED_FIFO priority."""
    rt = ["--rt-priority", str(max(0, loop_priority - RECORDER_BELOW))]
    return [*_cli(), "record", "--out", str(out), "--overwrite", *rt, *zflags]


def probe_argv(rate_hz: float, duration_s: float, stations_start_ns: int, rt_priority: int, summary: Path) -> list[str]:
    """The bare probe loop as a run starts it: at the stations' rate and priority, ``PROBE_PHASE`` of a period after
    their tick 0."""
    start = stations_start_ns + round(PROBE_PHASE / rate_hz * 1e9)
    argv = [sys.executable, "-m", "wavetele.kit.probe", "--rate-hz", f"{rate_hz}", "--duration", f"{duration_s}"]
    return [*argv, "--start-at-ns", str(start), "--rt-priority", str(rt_priority), "--summary-json", str(summary)]


def start_order(cfg: RunConfig, endpoint: str, start_ns: int) -> list[Child]:
    """The children of a run, in the order they start: recorder, netem, probe, slave, master (each with its flags)."""
    zflags = ["--session", cfg.session, "--connect", endpoint, "--listen", "tcp/127.0.0.1:0"]
    logs = cfg.out / "logs"
    sc_path = str(cfg.out / "scenario.toml")
    dur = ["--duration", f"{cfg.scenario.run.duration_s}"]
    timing = ["--start-at-ns", str(start_ns), "--rt-priority", str(cfg.rt_priority)]
    direct = [] if cfg.netem else ["--direct"]
    kids = []
    if cfg.record:
        kids.append(Child("record", recorder_argv(cfg.out / "run.mcap", cfg.rt_priority, zflags), logs / "record.log"))
    if cfg.view_port is not None:
        view = [
            *_cli(),
            "view",
            "--port",
            str(cfg.view_port),
            "--layout",
            str(cfg.out / "foxglove-layout.json"),
            "--summary-json",
            str(cfg.out / "view.summary.json"),
        ]
        kids.append(Child("view", [*view, *zflags], logs / "view.log"))
    if cfg.netem:
        netem = [
            *_cli(),
            "netem",
            "--scenario",
            sc_path,
            "--epoch-ns",
            str(start_ns),
            "--rt-priority",
            str(cfg.rt_priority),
            "--summary-json",
            str(cfg.out / "netem.summary.json"),
        ]
        kids.append(Child("netem", [*netem, *zflags], logs / "netem.log"))
    if cfg.probe:
        rate, summary = cfg.scenario.run.rate_hz, cfg.out / "probe.summary.json"
        probe = probe_argv(rate, cfg.scenario.run.duration_s, start_ns, cfg.rt_priority, summary)
        kids.append(Child("probe", probe, logs / "probe.log"))
    for role in ("slave", "master"):
        argv = [*_cli(), role, sc_path, *dur, *timing, *direct, "--summary-json", str(cfg.out / f"{role}.summary.json"), *zflags]
        kids.append(Child(role, argv, logs / f"{role}.log"))
    for k in kids:
        if cfg.verbose and k.role != "probe":
            k.argv += ["-v"] * cfg.verbose
        k.argv += cfg.extra_args.get(k.role, [])
    return kids


class Monitor:
    """Watches liveliness and, for the status line, the stations' newest status (``status/<role>``).

    The status waits in one-slot ring channels that Zenoh's threads fill without Python, so it
    costs this process nothing until the status line reads it, ten times a second.
    """

    def __init__(self, session: zenoh.Session, keys: SessionKeys):
        self.alive: set[str] = set()
        self.latest: dict[str, dict] = {}
        self._alive_sub = session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True)
        self._state_subs = {role: session.declare_subscriber(keys.status(role), RingChannel(1)) for role in ("master", "slave")}

    def _on_alive(self, sample: zenoh.Sample) -> None:
        role = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(role)
        else:
            self.alive.discard(role)

    def _refresh(self) -> None:
        for role, sub in self._state_subs.items():
            sample = sub.handler.try_recv()
            if sample is not None:
                with contextlib.suppress(Exception):
                    self.latest[role] = msgpack.unpackb(sample.payload.to_bytes())

    def status(self) -> str:
        self._refresh()
        m, s = self.latest.get("master", {}), self.latest.get("slave", {})
        if not m or not s:
            return "waiting for status"
        return (
            f"τ true≈{s.get('tau_ts', 0):.2f}s τ̂={s.get('tau_hat', 0):.2f}s  x_m={m.get('x', 0):+.3f} x_s={s.get('x', 0):+.3f}  "
            f"late {max(m.get('late_us', 0), s.get('late_us', 0)):.0f}µs  rejected {m.get('rejected', 0) + s.get('rejected', 0)}"
        )

    def close(self) -> None:
        for sub in (self._alive_sub, *self._state_subs.values()):
            sub.undeclare()


def run(cfg: RunConfig) -> tuple[int, dict]:
    """Run the processes to the end; returns (exit code, metrics)."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    if cfg.view_port == 0:  # resolved here, so the status line can say where to connect
        cfg.view_port = free_port()
    (cfg.out / "scenario.original.toml").write_text(cfg.scenario_path.read_text(encoding="utf-8"), encoding="utf-8")
    (cfg.out / "scenario.toml").write_text(dumps(cfg.scenario.to_dict()), encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = SessionKeys(cfg.session)
    # the queues every wavetele process uses: what this router forwards to a stalled recorder may wait up to the lease
    conf = apply_queues(zenoh.Config())
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    failed: list[str] = []
    cpu: dict[str, float] = {}
    with GracefulStop("run") as stop, zenoh.open(conf) as session, publish_logs(session, keys.log("run"), "run"):
        monitor = Monitor(session, keys)
        start_ns = time.time_ns() + 5_000_000_000
        kids = start_order(cfg, endpoint, start_ns)
        stop.before_exit = lambda: kill_all(kids)
        try:
            for k in kids:
                k.start()
            needed = {k.role for k in kids if k.role != "probe"}
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not needed <= monitor.alive:
                dead = [k for k in kids if k.poll() is not None]
                if dead or time.monotonic() > deadline or stop.is_set():
                    missing = sorted(needed - monitor.alive)
                    for k in dead:
                        failed.append(f"{k.role} exited before it was ready: {k.why()}")
                    if not dead:
                        failed.append(f"not ready after {READY_TIMEOUT_S:.0f} s: {', '.join(missing)}")
                    raise _Abort
                time.sleep(0.02)
            if time.time_ns() > start_ns:
                log.warning("processes became ready after the common start time")
            if cfg.view_port is not None:
                log.info(
                    f"run: live view on ws://127.0.0.1:{cfg.view_port} (Foxglove: Open connection → Foxglove WebSocket; "
                    f"Layouts → Import from file: {cfg.out / 'foxglove-layout.json'})",
                    extra=STDOUT,  # a status line: on stdout, as before
                )
            stations = [k for k in kids if k.role in ("master", "slave")]
            progress = Progress(f"run {cfg.scenario.run.name}", enabled=cfg.status)
            total = cfg.scenario.run.duration_s
            meter = CpuMeter({k.role: k.proc.pid for k in kids if k.proc is not None})
            begin_ns, end_ns = steady_window(start_ns, total)
            metering = False
            while any(k.poll() is None for k in stations):
                now_ns = time.time_ns()
                if not metering and not cpu and now_ns >= begin_ns:
                    meter.start()
                    metering = True
                elif metering and now_ns >= end_ns:
                    cpu, metering = meter.stop(), False
                if stop.is_set():
                    break
                for k in kids:
                    if k.poll() is not None and k.exit_code != 0 and not any(f.startswith(k.role) for f in failed):
                        failed.append(f"{k.role} died mid-run: {k.why()}")
                elapsed = max(0.0, (time.time_ns() - start_ns) / 1e9)
                progress(min(1.0, elapsed / total), monitor.status())
                time.sleep(0.1)
            progress.done(monitor.status())
        except _Abort:
            pass
        finally:
            stop_all(kids)
            monitor.close()
        for k in kids:
            if k.exit_code not in (0, None) and not any(f.startswith(k.role) for f in failed):
                failed.append(f"{k.role} failed: {k.why()}")
    for f in failed:
        log.error(f, extra=PLAIN)  # ``run: slave died mid-run: …``, as it always read
    metrics: dict = {}
    if cfg.record and (cfg.out / "run.mcap").exists():
        try:
            metrics = _analyse(cfg, failed)
        except Exception as exc:  # the recording is the record of the run: keep it, say why there are no metrics
            failed.append(
                f"analysis of {cfg.out / 'run.mcap'} failed ({type(exc).__name__}: {exc}); "
                f"the recording is intact, retry with: wavetele analyze {cfg.out / 'run.mcap'}"
            )
            log.error(failed[-1], extra=PLAIN)
    if metrics:
        metrics["cpu"] = cpu
        code = _judge(cfg, metrics, failed)
    else:
        code = 1 if failed else 0
    pipe = current()
    if pipe is not None:  # what went wrong is on the terminal before the caller reads the code (a thread writes it)
        pipe.flush()
    return (code if code else (130 if stop.signal_name else 0)), metrics


EXIT_INCOMPLETE = 3  # the run went through, but the recording lacks records the processes produced (metrics say which)


def _summaries(out: Path) -> dict[str, dict]:
    found = {}
    for role in ("master", "slave", "netem", "probe"):
        path = out / f"{role}.summary.json"
        if path.exists():
            found[role] = json.loads(path.read_text(encoding="utf-8"))
    return found


def completeness(summaries: dict[str, dict], recorded: dict[str, int]) -> dict:
    """Every stream a process produced for the recording against what the file holds, by the producers' own counters."""
    streams = {}
    for role, summary in summaries.items():
        for key, produced in summary.get("produced", {}).items():
            have = recorded.get(key, 0)
            streams[key] = {"producer": role, "produced": produced, "recorded": have, "missing": produced - have}
    return {"complete": bool(streams) and all(v["missing"] == 0 for v in streams.values()), "streams": streams}


def timing(summaries: dict[str, dict]) -> dict:
    """Each loop's lateness beside the bare probe's in the same run, with the ratios the targets are stated in."""
    probe = summaries.get("probe", {}).get("loop")
    out: dict = {"probe": _lateness(probe) if probe else None}
    for role in ("master", "slave"):
        loop = summaries.get(role, {}).get("loop")
        if loop:
            mine = _lateness(loop)
            if probe:
                mine["p99_vs_probe"] = _ratio(loop["lateness_us_p99"], probe["lateness_us_p99"])
                mine["late_share_vs_probe"] = _ratio(loop["late_share"], probe["late_share"])
            out[role] = mine
    netem = summaries.get("netem", {})
    if netem.get("directions"):
        # two measures: how late each copy left (a burst's last copies wait for the ones before them), and how late
        # the release thread began each release (its timing, as the probe's is), judged against the probe
        p99s = [d["lateness_us"]["p99"] for d in netem["directions"].values() if d["lateness_us"]["p99"] is not None]
        p99 = max(p99s, default=None)  # None: nothing was released (a run shorter than its delay)
        wake = (netem.get("wake_lateness_us") or {}).get("p99")
        out["netem"] = {
            "release_lateness_us_p99": p99,
            "wake_lateness_us_p99": wake,
            "p99_vs_probe": _ratio(wake, probe["lateness_us_p99"]) if probe and wake is not None else None,
        }
    return out


def _lateness(loop: dict) -> dict:
    keys = ("lateness_us_p50", "lateness_us_p99", "lateness_us_p999", "late_share", "missed_share", "body_us_p50")
    return {k: loop.get(k) for k in keys}


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None:  # an empty histogram (a loop that never ticked) has no percentiles
        return None
    return a / b if b else (None if a else 1.0)


def _judge(cfg: RunConfig, metrics: dict, failed: list[str]) -> int:
    """The run's verdict on its own files: completeness, timing against the probe, CPU; metrics.json rewritten."""
    summaries = _summaries(cfg.out)
    rec = completeness(summaries, metrics.get("source", {}).get("channels", {}))
    metrics["recording"] = rec
    metrics["recording_complete"] = rec["complete"]
    metrics["timing"] = timing(summaries)
    (cfg.out / "metrics.json").write_text(strict_json.dumps(metrics), encoding="utf-8")
    if failed:
        return 1
    if not rec["complete"]:
        short = ", ".join(f"{k} {v['recorded']} of {v['produced']}" for k, v in rec["streams"].items() if v["missing"])
        log.warning(
            f"WARNING: the recording is incomplete: {short or 'no producer counted anything'}; "
            f"metrics.json says which (recording.streams); exit code {EXIT_INCOMPLETE}",
            extra=PLAIN,
        )
        return EXIT_INCOMPLETE
    return 0


def _netem_timing(netem: dict | None) -> str:
    if not netem or netem.get("wake_lateness_us_p99") is None:
        return "; netem released nothing" if netem else ""
    return (
        f"; netem release p99 {netem['wake_lateness_us_p99']:.0f} µs (×{netem['p99_vs_probe'] or 0:.2f} probe), "
        f"per copy {netem['release_lateness_us_p99'] / 1e3:.1f} ms (bursts)"
    )


def _us(v: float | None) -> str:
    return "–" if v is None else f"{v:.0f}"


def cpu_line(cpu: dict[str, float]) -> str:
    """``cpu: 0.83 cores (master 0.18, …)`` for the exit summary."""
    parts = ", ".join(f"{k} {v:.2f}" for k, v in cpu.items() if k != "total")
    return f"cpu: {cpu.get('total', 0.0):.2f} cores ({parts})"


class _Abort(Exception):
    """Start-up failed; stop whatever did start."""


def kill_all(kids: list[Child]) -> None:
    """At a second signal: no child outlives the orchestrator that exits at once."""
    for k in kids:
        k.signal(signal.SIGKILL)


def stop_all(kids: list[Child]) -> None:
    """SIGINT to each child in turn, waiting for each (SIGKILL after the timeout)."""
    # stations first (they may still be finishing), then the infrastructure that records them
    order = sorted(kids, key=lambda k: ("master", "slave", "probe", "view", "netem", "record").index(k.role))
    for k in order:
        k.signal(signal.SIGINT)
        k.wait(STOP_TIMEOUT_S)


def check_startable(sc: Scenario) -> None:
    """Build everything the children will build from the scenario (stations, links: traces, tables,
    histograms), so bad input fails here with a clear error, before any output exists."""
    from wavetele.common.network.link import LinkModel
    from wavetele.master.station import MasterStation
    from wavetele.slave.station import SlaveStation

    MasterStation(sc)
    SlaveStation(sc)
    for direction, link in (("forward", sc.network.forward), ("backward", sc.network.backward)):
        LinkModel(link, seed=sc.network.seed, direction=direction)


def _analyse(cfg: RunConfig, failed: list[str]) -> dict:
    """Everything from the recording alone (as ``wavetele analyze``), plus the stations' own summaries."""
    from wavetele.analysis.analyze import analyze

    metrics = analyze(cfg.out / "run.mcap", cfg.out, scenario=cfg.scenario)
    metrics["processes_failed"] = failed
    for role in ("master", "slave", "view"):
        p = cfg.out / f"{role}.summary.json"
        if p.exists():
            metrics[role] = json.loads(p.read_text(encoding="utf-8"))
    (cfg.out / "metrics.json").write_text(strict_json.dumps(metrics), encoding="utf-8")
    return metrics


def impaired(sc: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario with the one-line impairments (--delay, --loss, …) in its [network], which netem reads."""
    clauses = clauses_of(args)
    if clauses and args.no_netem:
        raise ConfigError(", ".join(f for f, _ in clauses), "", "impairments need netem: leave out --no-netem")
    return replace(sc, network=apply_impairment_args(sc.network, args)) if clauses else sc


def main(args: argparse.Namespace) -> int:
    path = scenario_path(args.scenario)
    sc = scenario_from_args(path, mode=args.mode, duration_s=args.duration, overrides=args.set)
    sc = impaired(sc, args)
    check_startable(sc)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = args.out or Path("recordings") / f"run-{sc.run.name}-{stamp}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(str(out), "--out", f"cannot create the output folder: {exc.strerror}") from None
    cfg = RunConfig(
        sc,
        path,
        out,
        args.session or f"run-{secrets.token_hex(4)}",
        netem=not args.no_netem,
        status=not args.quiet,
        verbose=args.verbose,  # its own -q is about its status line, not the children's records
        rt_priority=args.rt_priority,
        view_port=args.view,
    )
    code, metrics = run(cfg)
    if metrics:
        print(headline_json(metrics))
        if metrics.get("cpu"):
            print(cpu_line(metrics["cpu"]))
        t = metrics.get("timing", {})
        if t.get("probe"):
            print(
                "timing: "
                + ", ".join(
                    f"{r} p99 {_us(v['lateness_us_p99'])} µs (×{v.get('p99_vs_probe') or 0:.2f} probe)"
                    for r, v in t.items()
                    if r in ("master", "slave")
                )
                + f", probe p99 {_us(t['probe']['lateness_us_p99'])} µs"
                + _netem_timing(t.get("netem"))
            )
        print(
            f"recording {'complete' if metrics.get('recording_complete') else 'INCOMPLETE'}; "
            f"wrote {out}/run.mcap, metrics.json, overview.png"
        )
    return code
