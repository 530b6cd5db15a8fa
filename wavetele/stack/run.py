"""``wavetele run``: the main job — recorder, netem, slave and master as separate OS processes.

On localhost: a rendezvous endpoint on a free port (this process's own Zenoh session in
router mode, which the children connect to; they gossip and link directly), children
started in their own process groups, readiness by polling their liveliness tokens, a
common start time so the delay profiles line up with the simulator, a live status line,
and at the end: every child reaped, ``run.mcap``, ``metrics.json`` and the plots.
"""

from __future__ import annotations

import argparse
import contextlib
import json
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

from wavetele.analysis.runfiles import headline_json, json_safe
from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.common.scenario import Scenario, load_scenario, shipped_path
from wavetele.kit.progress import Progress
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.station_process import DEFAULT_SCENARIO
from wavetele.kit.tomlout import dumps
from wavetele.sim.command import apply_overrides

__all__ = ["RunConfig", "free_port", "register", "run"]

READY_TIMEOUT_S = 20.0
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
    extra_args: dict[str, list[str]] = field(default_factory=dict)  # role → extra CLI flags (tests)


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
            self.proc = subprocess.Popen(self.argv, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)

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


def _children(cfg: RunConfig, endpoint: str, start_ns: int) -> list[Child]:
    zflags = ["--session", cfg.session, "--connect", endpoint, "--listen", "tcp/127.0.0.1:0"]
    logs = cfg.out / "logs"
    sc_path = str(cfg.out / "scenario.toml")
    dur = ["--duration", f"{cfg.scenario.run.duration_s}"]
    timing = ["--start-at-ns", str(start_ns), "--rt-priority", str(cfg.rt_priority)]
    direct = [] if cfg.netem else ["--direct"]
    kids = []
    if cfg.record:
        kids.append(
            Child("record", [*_cli(), "record", "--out", str(cfg.out / "run.mcap"), "--overwrite", *zflags], logs / "record.log")
        )
    if cfg.netem:
        netem = [*_cli(), "netem", "--scenario", sc_path, "--epoch-ns", str(start_ns), "--rt-priority", str(cfg.rt_priority)]
        kids.append(Child("netem", [*netem, *zflags], logs / "netem.log"))
    for role in ("slave", "master"):
        argv = [*_cli(), role, sc_path, *dur, *timing, *direct, "--summary-json", str(cfg.out / f"{role}.summary.json"), *zflags]
        kids.append(Child(role, argv, logs / f"{role}.log"))
    for k in kids:
        k.argv += cfg.extra_args.get(k.role, [])
    return kids


class Monitor:
    """Watches liveliness and, for the status line, the stations' newest telemetry.

    The telemetry waits in one-slot ring channels that Zenoh's threads fill without Python,
    so 2 × 1 kHz of state costs this process nothing until the status line reads it.
    """

    def __init__(self, session: zenoh.Session, keys: SessionKeys):
        self.alive: set[str] = set()
        self.latest: dict[str, dict] = {}
        self._alive_sub = session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True)
        self._state_subs = {role: session.declare_subscriber(keys.state(role), RingChannel(1)) for role in ("master", "slave")}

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
            return "waiting for telemetry"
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
    (cfg.out / "scenario.original.toml").write_text(cfg.scenario_path.read_text(encoding="utf-8"), encoding="utf-8")
    (cfg.out / "scenario.toml").write_text(dumps(cfg.scenario.to_dict()), encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = SessionKeys(cfg.session)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    say = print if cfg.status else (lambda *a, **k: None)
    failed: list[str] = []
    with GracefulStop("run") as stop, zenoh.open(conf) as session:
        monitor = Monitor(session, keys)
        start_ns = time.time_ns() + 5_000_000_000
        kids = _children(cfg, endpoint, start_ns)
        stop.before_exit = lambda: kill_all(kids)
        try:
            for k in kids:
                k.start()
            needed = {k.role for k in kids}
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
                say("run: warning: processes became ready after the common start time", file=sys.stderr)
            stations = [k for k in kids if k.role in ("master", "slave")]
            progress = Progress(f"run {cfg.scenario.run.name}", enabled=cfg.status)
            total = cfg.scenario.run.duration_s
            while any(k.poll() is None for k in stations):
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
            _stop_all(kids)
            monitor.close()
        for k in kids:
            if k.exit_code not in (0, None) and not any(f.startswith(k.role) for f in failed):
                failed.append(f"{k.role} failed: {k.why()}")
    for f in failed:
        print(f"run: {f}", file=sys.stderr)
    metrics: dict = {}
    if cfg.record and (cfg.out / "run.mcap").exists():
        try:
            metrics = _analyse(cfg, failed)
        except Exception as exc:  # the recording is the record of the run: keep it, say why there are no metrics
            failed.append(f"analysis of {cfg.out / 'run.mcap'} failed ({type(exc).__name__}: {exc}); "
                          f"the recording is intact, retry with: wavetele analyze {cfg.out / 'run.mcap'}")  # fmt: skip
            print(f"run: {failed[-1]}", file=sys.stderr)
    return (1 if failed else (130 if stop.signal_name else 0)), metrics


class _Abort(Exception):
    """Start-up failed; stop whatever did start."""


def kill_all(kids: list[Child]) -> None:
    """At a second signal: no child outlives the orchestrator that exits at once."""
    for k in kids:
        k.signal(signal.SIGKILL)


def _stop_all(kids: list[Child]) -> None:
    # stations first (they may still be finishing), then the infrastructure that records them
    order = sorted(kids, key=lambda k: ("master", "slave", "netem", "record").index(k.role))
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
    for role in ("master", "slave"):
        p = cfg.out / f"{role}.summary.json"
        if p.exists():
            metrics[role] = json.loads(p.read_text(encoding="utf-8"))
    (cfg.out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n", encoding="utf-8")
    return metrics


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="the main job: netem, slave, master and recorder as real processes on localhost", description=__doc__
    )
    p.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"scenario TOML or shipped name (default: {DEFAULT_SCENARIO})"
    )
    p.add_argument("--duration", type=float, metavar="S", help="override run.duration_s")
    p.add_argument("--mode", help="override control.mode")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any scenario key (repeatable)")
    p.add_argument("--out", type=Path, help="output folder (default: recordings/run-<name>-<time>)")
    p.add_argument("--session", help="session name (default: a fresh random one)")
    p.add_argument("--no-netem", action="store_true", help="connect master and slave directly")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=10,
        metavar="N",
        help="SCHED_FIFO priority for the loops and netem's release thread, where permitted (0: off; default 10)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    path = Path(args.scenario)
    if not path.exists() and not path.suffix:
        path = shipped_path(args.scenario)
    sc = load_scenario(path)
    if args.mode:
        sc = sc.with_mode(args.mode)
    if args.duration is not None:
        if args.duration <= 0:
            raise ConfigError("--duration", str(args.duration), "must be positive")
        sc = replace(sc, run=replace(sc.run, duration_s=args.duration))
    sc = apply_overrides(sc, args.set)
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
        rt_priority=args.rt_priority,
    )
    code, metrics = run(cfg)
    if metrics:
        print(headline_json(metrics))
        print(f"wrote {out}/run.mcap, metrics.json, overview.png")
    return code
