"""A station as a real-time OS process: the common step code plus Zenoh, clocks and safety.

The loop body per tick: drain the packets Zenoh queued since the last tick, decode them
strictly (drops counted by reason, logged at a bounded rate), step the station, publish its
packet and its telemetry. Everything slow (clock sync, peer watching) runs on other threads
and only leaves a value for the loop to read.

No Python runs per arrival: the wave packets wait in a Zenoh FIFO channel and the peer's
telemetry in a one-slot ring, both filled by Zenoh's threads without the GIL. With Python
callbacks there, a callback thread (normal priority) holding the GIL was preempted by the
SCHED_FIFO loops and held up the next tick (measured side by side: p99 lateness 400–450 µs
and 0.23–0.44 % missed deadlines with callbacks, 140–220 µs and 0.01–0.15 % without). A packet's
arrival time is the tick that takes it, as in the lockstep simulator: the delay the loop sees.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import msgpack
import zenoh
from zenoh.handlers import FifoChannel, RingChannel

from wavetele import __version__
from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.common.packets import M2S, S2M, decode, encode
from wavetele.common.scenario import Scenario, load_scenario, shipped_path
from wavetele.common.station import expand_fields
from wavetele.common.telemetry import encode_state
from wavetele.kit.clocksync import ClockResponder, ClockSync
from wavetele.kit.pacing import Pacer, SystemClock
from wavetele.kit.ratelog import RateLimitedLog
from wavetele.kit.realtime import make_io_realtime, make_realtime
from wavetele.kit.record_barrier import RECORD_WAIT_S, wait_until_recorded
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import add_zenoh_args, declare_data_publisher, declare_wave_publisher, open_session
from wavetele.master.station import MasterStation
from wavetele.sim.command import apply_overrides
from wavetele.slave.station import SlaveStation

__all__ = ["PeerWatch", "StationProcessConfig", "add_station_args", "config_from_args", "run_station"]

DEFAULT_SCENARIO = "paper-fig9"
INBOX_SAMPLES = 100_000  # Zenoh-side queue of arrivals (100 s at 1 kHz); the loop drains it every tick


@dataclass(frozen=True)
class StationProcessConfig:
    role: str  # "master" or "slave"
    scenario: Scenario
    scenario_toml: str  # the file's text, recorded with the run
    session: str
    duration_s: float | None  # None: until stopped
    direct: bool  # no netem: listen on the peer's "sent" key
    start_at_ns: int | None  # wall-clock time of tick 0 (aligns master, slave and netem)
    clock_offset_ns: int  # artificial offset of this process's clock (for tests)
    telemetry_every: int
    incarnation: int
    summary_json: Path | None
    quiet: bool
    rt_priority: int = 0

    def __post_init__(self) -> None:
        period_s = self.telemetry_every / self.scenario.run.rate_hz
        if period_s > self.scenario.safety.link_timeout_s / 2:
            raise ConfigError(
                "--telemetry-every",
                str(self.telemetry_every),
                f"telemetry every {period_s * 1e3:.0f} ms is too sparse for the peer's "
                f"{self.scenario.safety.link_timeout_s * 1e3:.0f} ms link timeout (at most half of it)",
            )


def add_station_args(p: argparse.ArgumentParser, role: str) -> None:
    p.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"scenario TOML or shipped name (default: {DEFAULT_SCENARIO})"
    )
    p.add_argument("--rate-hz", type=float, help="loop rate (default: the scenario's run.rate_hz, 1000)")
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: the scenario's; 0 = run until stopped)"
    )
    p.add_argument("--mode", help="override control.mode")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any scenario key (repeatable)")
    p.add_argument("--direct", action="store_true", help="no netem in between: listen on the peer's sent key")
    p.add_argument("--start-at-ns", type=int, metavar="NS", help="wall-clock time (time.time_ns) of tick 0")
    p.add_argument(
        "--clock-offset-s", type=float, default=0.0, metavar="S", help="shift this process's clock (tests of clock sync)"
    )
    p.add_argument("--telemetry-every", type=int, default=1, metavar="N", help="publish state every N ticks (default 1)")
    p.add_argument("--summary-json", type=Path, metavar="FILE", help="also write the exit summary as JSON")
    p.add_argument("--quiet", action="store_true", help="only errors on stderr")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run the control loop SCHED_FIFO at priority N (needs root or CAP_SYS_NICE; default 0: normal scheduling)",
    )
    add_zenoh_args(p, listens_on_rendezvous=(role == "slave"))


def config_from_args(args: argparse.Namespace, role: str) -> StationProcessConfig:
    path = Path(args.scenario)
    if not path.exists() and not path.suffix:
        path = shipped_path(args.scenario)
    sc = load_scenario(path)
    if args.mode:
        sc = sc.with_mode(args.mode)
    sc = apply_overrides(sc, args.set)
    if args.rate_hz is not None:
        sc = apply_overrides(sc, [f"run.rate_hz={args.rate_hz}"])
    duration = sc.run.duration_s if args.duration is None else args.duration
    if duration < 0:
        raise ConfigError("--duration", str(duration), "must be ≥ 0")
    if args.telemetry_every < 1:
        raise ConfigError("--telemetry-every", str(args.telemetry_every), "must be ≥ 1")
    return StationProcessConfig(
        role=role,
        scenario=replace(sc, run=replace(sc.run, duration_s=duration or sc.run.duration_s)),
        scenario_toml=path.read_text(encoding="utf-8"),
        session=args.session,
        duration_s=duration or None,
        direct=args.direct,
        start_at_ns=args.start_at_ns,
        clock_offset_ns=round(args.clock_offset_s * 1e9),
        telemetry_every=args.telemetry_every,
        incarnation=random.getrandbits(32),
        summary_json=args.summary_json,
        quiet=args.quiet,
        rt_priority=args.rt_priority,
    )


class PeerWatch:
    """Is the link usable? The peer's liveliness token (gone 2–3 ms after a kill) and the age of
    its telemetry (a frozen peer keeps its token until the lease, seconds later), both off the
    netem path; and, when netem is in between, netem's own token. A blackout netem imposes on
    purpose leaves every token in place: it is the control law's business, not a lost link."""

    def __init__(self, session: zenoh.Session, keys: SessionKeys, peer_role: str, timeout_s: float, *, via_netem: bool):
        self.timeout_ns = round(timeout_s * 1e9)
        self.present = False
        self.netem_present = not via_netem
        self.last_state_ns = 0
        self._state = session.declare_subscriber(keys.state(peer_role), RingChannel(1))
        self._subs = [session.liveliness().declare_subscriber(keys.alive(peer_role), self._on_alive, history=True), self._state]
        if via_netem:
            self._subs.append(session.liveliness().declare_subscriber(keys.alive("netem"), self._on_netem, history=True))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.present = sample.kind == zenoh.SampleKind.PUT

    def _on_netem(self, sample: zenoh.Sample) -> None:
        self.netem_present = sample.kind == zenoh.SampleKind.PUT

    def alive(self) -> bool:
        """Called once a tick: the peer's telemetry waits in a one-slot ring, so no Python runs per sample."""
        now = time.monotonic_ns()
        if self._state.handler.try_recv() is not None:
            self.last_state_ns = now
        return self.present and self.netem_present and now - self.last_state_ns < self.timeout_ns


def run_station(cfg: StationProcessConfig, zconf: zenoh.Config) -> int:
    """Run one station until its duration ends or a signal stops it; returns the exit code."""
    sc = cfg.scenario
    master = cfg.role == "master"
    peer_role = "slave" if master else "master"
    in_dir, out_dir = ("s2m", "m2s") if master else ("m2s", "s2m")
    direction_in = S2M if master else M2S
    keys = SessionKeys(cfg.session)
    clock = SystemClock(cfg.clock_offset_ns)
    period_ns = round(1e9 / sc.run.rate_hz)
    log = RateLimitedLog(cfg.role)
    say = (lambda msg: None) if cfg.quiet else (lambda msg: print(f"{cfg.role}: {msg}", file=sys.stderr, flush=True))
    drops: dict[str, int] = {}
    make_io_realtime(cfg.rt_priority)  # refused or not, the loop's own call below reports it
    with GracefulStop(cfg.role) as stop, open_session(zconf) as zs:
        token = zs.liveliness().declare_token(keys.alive(cfg.role))
        in_key = keys.sent(in_dir) if cfg.direct else keys.recv(in_dir)
        sub = zs.declare_subscriber(in_key, FifoChannel(INBOX_SAMPLES))
        inbox = sub.handler
        peer = PeerWatch(zs, keys, peer_role, sc.safety.link_timeout_s, via_netem=not cfg.direct)
        wave_pub = declare_wave_publisher(zs, keys.sent(out_dir))
        state_pub = declare_data_publisher(zs, keys.state(cfg.role))
        meta_pub = declare_data_publisher(zs, keys.meta(cfg.role))
        responder = ClockResponder(zs, keys.clock(cfg.role), clock)
        sync = ClockSync(zs, keys.clock(peer_role), clock).start()
        t0 = cfg.start_at_ns if cfg.start_at_ns is not None else clock.now_ns() + 200_000_000
        station_cls = MasterStation if master else SlaveStation
        station = station_cls(sc, session=cfg.session, incarnation=cfg.incarnation, t0_ns=t0)
        names = expand_fields(station.fields, sc.run.dof)
        pacer = Pacer(period_ns, clock)
        n_ticks = sc.n_ticks if cfg.duration_s else None
        meta = {
            "role": cfg.role,
            "session": cfg.session,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "version": __version__,
            "start_ns": t0,
            "incarnation": cfg.incarnation,
            "rate_hz": sc.run.rate_hz,
            "mode": sc.control.mode,
            "scenario_name": sc.run.name,
            "scenario_toml": cfg.scenario_toml,
        }
        state = {"offset": None, "alive": None, "lost_at": 0, "last_body": 0}
        decode_packet = decode
        session_name, dof = cfg.session, sc.run.dof
        meta_every = max(1, round(sc.run.rate_hz))

        def body(k: int, now: int) -> None:
            started = time.perf_counter_ns()
            packets, rx = [], []
            while (sample := inbox.try_recv()) is not None:
                res = decode_packet(sample.payload.to_bytes(), session=session_name, direction=direction_in, dof=dof)
                if res.packet is None:
                    drops[res.reason] = drops.get(res.reason, 0) + 1
                    log.event(res.reason)
                else:
                    packets.append(res.packet)
                    rx.append(now)
            est = sync.estimate
            if est is not None and est.offset_ns != state["offset"]:
                state["offset"] = est.offset_ns
                station.port.set_clock_offset(est.offset_ns)
            alive = peer.alive()
            if alive != state["alive"]:
                state["alive"] = alive
                say(f"peer {peer_role} {'present' if alive else 'lost'} at tick {k}")
            pkt = station.step(k, packets, rx_ns=rx, send_ns=clock.now_ns(), peer_alive=alive)
            wave_pub.put(encode(pkt))
            if k % cfg.telemetry_every == 0:
                state_pub.put(
                    encode_state(
                        names,
                        station.telemetry(),
                        tick=k,
                        t_ns=now,
                        late_us=(now - (t0 + k * period_ns)) / 1e3,
                        body_us=state["last_body"] / 1e3,
                        rx_n=len(packets),
                        peer_alive=int(alive),
                        rejected=sum(drops.values()) + _gate_rejects(station.port.gate.counts),
                        clock_offset_ns=state["offset"] or 0,
                    )
                )
            if k % meta_every == 0:
                meta_pub.put(msgpack.packb({**meta, "clock_offset_ns": state["offset"], "tick": k}))
            state["last_body"] = time.perf_counter_ns() - started

        rt = make_realtime(cfg.rt_priority)
        say(
            f"session {cfg.session}, {sc.control.mode}, {sc.run.rate_hz:g} Hz, listening on {in_key}; "
            f"loop {'SCHED_FIFO ' + str(cfg.rt_priority) if not rt else 'normal scheduling (' + rt + ')'}"
        )
        try:
            pacer.run(t0, body, n_ticks=n_ticks, should_stop=stop.is_set)
        finally:
            sync.stop()
            for entity in (sub, responder.queryable, token):
                entity.undeclare()
        recorded = wait_until_recorded(zs, keys, meta_pub, meta, timeout_s=RECORD_WAIT_S)
        if recorded.startswith("not"):
            say(f"the recorder lags: its file may lack this process's last messages ({recorded})")
        summary = {
            "role": cfg.role,
            "stopped_by": stop.signal_name or "end",
            "loop": pacer.stats.summary(),
            "rx_drops": drops,
            "gate": dict(station.port.gate.counts),
            "sent": station.seq,
            "clock_offset_ns": state["offset"],
            "clock_rtt_ns": sync.estimate.rtt_ns if sync.estimate else None,
            "scheduling": f"SCHED_FIFO {cfg.rt_priority}" if not rt else f"normal ({rt})",
            "recorded": recorded,
        }
    if cfg.summary_json:
        cfg.summary_json.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if not cfg.quiet:
        loop = summary["loop"]
        print(
            f"{cfg.role}: {loop['ticks']} ticks, late {loop['late_ticks']} ({loop['late_share']:.2%}), missed {loop['missed_deadlines']}, "
            f"lateness p50/p99/max {loop['lateness_us_p50']:.0f}/{loop['lateness_us_p99']:.0f}/{loop['lateness_us_max']:.0f} µs, "
            f"body p99 {loop['body_us_p99']:.0f} µs, drops {drops or 'none'}",
            file=sys.stderr,
        )
    return 0


def _gate_rejects(counts: dict[str, int]) -> int:
    return sum(n for reason, n in counts.items() if reason not in ("newest", "late"))
