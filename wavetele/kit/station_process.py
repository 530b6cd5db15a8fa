"""A station as a real-time OS process: the common step code plus Zenoh, clocks and safety.

The loop body per tick (``StationLoop.tick``): drain the packets Zenoh queued since the last
tick, decode them strictly (drops counted by reason, logged at a bounded rate), step the
station, put its wave packet, and hand the telemetry row and the packet's bytes to the outbox
(``wavetele.kit.outbox``), whose own thread publishes them for the recorder as one batch every
20 ms with reliable, blocking delivery (kicked by the loop after its tick, so the batch is packed
while the loop sleeps). The real-time path may drop a late packet; the
recording path may not. Twenty times a second the loop also puts a small ``status`` map, the
peer's proof of life and the status line's feed. Everything slow (clock sync, peer watching)
runs on other threads and only leaves a value for the loop to read.

No Python runs per arrival: the wave packets wait in a Zenoh FIFO channel and the peer's
status in one-slot rings, all filled by Zenoh's threads without the GIL. With Python
callbacks there, a callback thread (normal priority) holding the GIL was preempted by the
SCHED_FIFO loops and held up the next tick (measured side by side: p99 lateness 400–450 µs
and 0.23–0.44 % missed deadlines with callbacks, 140–220 µs and 0.01–0.15 % without). A packet's
arrival time is the tick that takes it, as in the lockstep simulator: the delay the loop sees.
"""

from __future__ import annotations

import argparse
import logging
import os
import random
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import msgpack
import zenoh
from zenoh.handlers import FifoChannel, RingChannel

from wavetele import __version__
from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.common.packets import layout
from wavetele.common.scenario import Scenario, scenario_from_args, scenario_path
from wavetele.common.station import Station, expand_fields
from wavetele.common.telemetry import telemetry_names
from wavetele.kit import strict_json
from wavetele.kit.clocksync import ClockResponder, ClockSync
from wavetele.kit.cpu import own_cpu_seconds
from wavetele.kit.logs import publish_logs
from wavetele.kit.outbox import BatchOutbox
from wavetele.kit.pacing import Pacer, SystemClock
from wavetele.kit.ratelog import RateLimitedLog
from wavetele.kit.realtime import make_io_realtime, make_realtime
from wavetele.kit.record_barrier import RECORD_WAIT_S, RecorderWatch, wait_until_recorded
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import (
    declare_data_publisher,
    declare_record_publisher,
    declare_wave_publisher,
    open_session,
)

__all__ = [
    "PeerWatch",
    "Role",
    "StationLoop",
    "StationProcessConfig",
    "config_from_args",
    "run_station",
]

INBOX_SAMPLES = 100_000  # Zenoh-side queue of arrivals (100 s at 1 kHz); the loop drains it every tick
SWITCH_INTERVAL_S = 100e-6  # Python's default 5 ms would let the outbox thread hold the GIL that long against the loop
log = logging.getLogger(__name__)  # through wavetele.kit.logs: a queue put, never I/O on the loop's thread
_LOG = RateLimitedLog(log)


@dataclass(frozen=True)
class StationProcessConfig:
    role: Role  # which station, its keys and its peer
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
    quiet: bool  # -q given: kept for callers; what stderr shows is the logging level's business (kit.logs)
    rt_priority: int = 0


def config_from_args(args: argparse.Namespace, role: Role) -> StationProcessConfig:
    path = scenario_path(args.scenario)
    sc = scenario_from_args(
        path, mode=args.mode, duration_s=args.duration, overrides=args.set, rate_hz=args.rate_hz, zero_duration_ok=True
    )
    duration = sc.run.duration_s if args.duration is None else args.duration  # 0: until stopped
    if args.telemetry_every < 1:
        raise ConfigError("--telemetry-every", str(args.telemetry_every), "must be ≥ 1")
    return StationProcessConfig(
        role=role,
        scenario=sc,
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
        self._look_ns = self.timeout_ns // 10
        self._next_look_ns = 0
        self.present = False
        self.netem_present = not via_netem
        self.last_state_ns = 0
        # proof of life: the peer's status, or its batches (a replayed recording has those, not the status)
        self._heard = [session.declare_subscriber(k, RingChannel(1)) for k in (keys.status(peer_role), keys.state(peer_role))]
        self._subs = [session.liveliness().declare_subscriber(keys.alive(peer_role), self._on_alive, history=True), *self._heard]
        if via_netem:
            self._subs.append(session.liveliness().declare_subscriber(keys.alive("netem"), self._on_netem, history=True))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.present = sample.kind == zenoh.SampleKind.PUT

    def _on_netem(self, sample: zenoh.Sample) -> None:
        self.netem_present = sample.kind == zenoh.SampleKind.PUT

    def alive(self) -> bool:
        """Called once a tick: the peer's messages wait in one-slot rings, so no Python runs per sample; the
        rings are looked at ten times per timeout (each look is two calls into Zenoh, ~4 µs of a cold tick)."""
        now = time.monotonic_ns()
        if now >= self._next_look_ns:
            self._next_look_ns = now + self._look_ns
            for sub in self._heard:
                if sub.handler.try_recv() is not None:
                    self.last_state_ns = now
        return self.present and self.netem_present and now - self.last_state_ns < self.timeout_ns


@dataclass(frozen=True)
class Role:
    """What makes a station process the master or the slave: names, keys in and out, its station class."""

    name: str  # "master" or "slave"
    peer: str  # the other station's name
    out_dir: str  # the direction it sends ("m2s" for the master)
    in_dir: str  # the direction it receives
    direction_in: int  # the wire's direction code of what it receives (packets.M2S / S2M)
    station: type[Station]  # MasterStation or SlaveStation (``wavetele.master``, ``wavetele.slave`` define their roles)


# ``status/<role>``, a small map from the loop itself: the peer's proof of life (a frozen peer keeps its liveliness
# token until the lease) and the status line's feed; at most half the link timeout apart, 20 a second by default
STATUS_EVERY_S = 0.05


class StationLoop:
    """One tick of a station process, and the state carried from one tick to the next."""

    def __init__(
        self,
        cfg: StationProcessConfig,
        role: Role,
        station,
        inbox,
        peer: PeerWatch,
        sync: ClockSync,
        pubs: dict,
        outbox: BatchOutbox,
        *,
        t0_ns: int,
        period_ns: int,
        clock: SystemClock,
        say,
    ):
        sc = cfg.scenario
        self.cfg, self.role, self.station, self.inbox, self.peer, self.sync = cfg, role, station, inbox, peer, sync
        self.wave_put, self.status_put, self.meta_put = pubs["wave"].put, pubs["status"].put, pubs["meta"].put
        self.outbox, self.clock, self.say = outbox, clock, say
        self.decode = layout(cfg.session, role.direction_in, station.dof).decode
        self.encode = layout(cfg.session, station.direction_out, station.dof).encode
        self.t0_ns, self.period_ns = t0_ns, period_ns
        self.drops: dict[str, int] = {}
        self.rejected = 0  # dropped by the decoder
        self.decoded = 0  # handed to the station, whose gate may still drop them
        self.offset: int | None = None
        self.alive: bool | None = None
        self.last_body_ns = 0
        self.rows = 0
        self.meta: dict = {}
        self.meta_every = max(1, round(sc.run.rate_hz))
        self.status_every = max(1, round(sc.run.rate_hz * min(STATUS_EVERY_S, sc.safety.link_timeout_s / 2)))
        self.flush_every = max(1, round(sc.run.rate_hz * outbox.period_s))
        names = outbox.names
        x = "x" if "x" in names else "x.0"
        self._status_idx = {k: names.index(k) for k in ("tick", "late_us", "rejected", "tau_hat", "tau_ts")}
        self._status_idx["x"] = names.index(x)

    def tick(self, k: int, now: int) -> None:
        started = time.perf_counter_ns()
        cfg, station, decode = self.cfg, self.station, self.decode
        packets, rx = [], []
        while (sample := self.inbox.try_recv()) is not None:
            res = decode(sample.payload.to_bytes())
            if res.packet is None:
                self.drops[res.reason] = self.drops.get(res.reason, 0) + 1
                self.rejected += 1
                _LOG.event(res.reason)
            else:
                packets.append(res.packet)
                rx.append(now)
                self.decoded += 1
        est = self.sync.estimate
        if est is not None and est.offset_ns != self.offset:
            self.offset = est.offset_ns
            station.port.set_clock_offset(est.offset_ns)
        alive = self.peer.alive()
        if alive != self.alive:
            was, self.alive = self.alive, alive
            # a warning only when a present peer goes: before its first sign of life it is only "not yet"
            (log.warning if was and not alive else log.info)(
                "peer %s %s at tick %d", self.role.peer, "present" if alive else "lost", k
            )
        pkt = station.step(k, packets, rx_ns=rx, send_ns=self.clock.now_ns(), peer_alive=alive)
        data = self.encode(pkt)
        self.wave_put(data)
        outbox = self.outbox
        outbox.sent(data)
        row = None
        if k % cfg.telemetry_every == 0:
            admitted = station.port.gate.counts  # the gate's verdicts: accepted ones are "newest" or "late"
            row = (
                k,
                now,
                (now - self.t0_ns - k * self.period_ns) / 1e3,
                self.last_body_ns / 1e3,
                len(packets),
                int(alive),
                self.rejected + self.decoded - admitted.get("newest", 0) - admitted.get("late", 0),
                self.offset or 0,
                *station.telemetry(),
            )
            outbox.row(row)
            self.rows += 1
        if k % self.status_every == 0:
            self.status_put(msgpack.packb({} if row is None else {n: row[i] for n, i in self._status_idx.items()}))
        if k % self.meta_every == 0:
            self.meta_put(msgpack.packb({**self.meta, "clock_offset_ns": self.offset, "tick": k}))
        if k % self.flush_every == self.flush_every - 1:
            outbox.kick()
        self.last_body_ns = time.perf_counter_ns() - started


def run_station(cfg: StationProcessConfig, zconf: zenoh.Config) -> int:
    """Run one station until its duration ends or a signal stops it; returns the exit code."""
    sc, role, name = cfg.scenario, cfg.role, cfg.role.name
    keys = SessionKeys(cfg.session)
    clock = SystemClock(cfg.clock_offset_ns)
    period_ns = round(1e9 / sc.run.rate_hz)
    say = log.info
    make_io_realtime(cfg.rt_priority)  # refused or not, the loop's own call below reports it
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)  # the outbox thread hands the GIL back within this when the loop wakes
    cpu0 = own_cpu_seconds()
    with GracefulStop(name) as stop, open_session(zconf) as zs, publish_logs(zs, keys.log(name), name) as logs_out:
        in_key = keys.sent(role.in_dir) if cfg.direct else keys.recv(role.in_dir)
        sub = zs.declare_subscriber(in_key, FifoChannel(INBOX_SAMPLES))
        peer = PeerWatch(zs, keys, role.peer, sc.safety.link_timeout_s, via_netem=not cfg.direct)
        pubs = {
            "wave": declare_wave_publisher(zs, keys.sent(role.out_dir)),
            "status": declare_data_publisher(zs, keys.status(name)),
            "meta": declare_data_publisher(zs, keys.meta(name)),
        }
        record_pub = declare_record_publisher(zs, keys.state(name))
        responder = ClockResponder(zs, keys.clock(name), clock)
        sync = ClockSync(zs, keys.clock(role.peer), clock).start()
        t0 = cfg.start_at_ns if cfg.start_at_ns is not None else clock.now_ns() + 200_000_000
        station = role.station(sc, session=cfg.session, incarnation=cfg.incarnation, t0_ns=t0)
        # ready (the token ``run`` and the peer wait for) once the station is built: a MuJoCo slave imports mujoco and
        # compiles its model there, up to 2 s on a loaded machine, which made it miss the common start
        token = zs.liveliness().declare_token(keys.alive(name))
        names = telemetry_names(expand_fields(station.fields, sc.run.dof))
        recorder = RecorderWatch(zs, keys)
        outbox = BatchOutbox(record_pub.put, names, with_sent=True, name=f"{name}-outbox", ready=recorder, kicked=True).start()
        loop = StationLoop(
            cfg, role, station, sub.handler, peer, sync, pubs, outbox, t0_ns=t0, period_ns=period_ns, clock=clock, say=say
        )
        loop.meta = meta = {
            "role": name,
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
            "fields": names,
        }
        pacer = Pacer(period_ns, clock)
        rt = make_realtime(cfg.rt_priority)
        say(
            f"session {cfg.session}, {sc.control.mode}, {sc.run.rate_hz:g} Hz, listening on {in_key}; "
            f"loop {'SCHED_FIFO ' + str(cfg.rt_priority) if not rt else 'normal scheduling (' + rt + ')'}"
        )
        try:
            pacer.run(t0, loop.tick, n_ticks=sc.n_ticks if cfg.duration_s else None, should_stop=stop.is_set)
        finally:
            sync.stop()
            for entity in (sub, responder.queryable, token, recorder):
                entity.undeclare()
        cpu_loop = own_cpu_seconds() - cpu0
        flushed = outbox.close(RECORD_WAIT_S)
        recorded = wait_until_recorded(zs, keys, pubs["meta"], meta, timeout_s=RECORD_WAIT_S)
        if recorded.startswith("not") or not flushed:
            log.warning("the recorder lags: its file may lack this process's last messages (%s)", recorded)
        summary = {
            "role": name,
            "stopped_by": stop.signal_name or "end",
            "loop": pacer.stats.summary(),
            "cpu_s": cpu_loop,
            "rx_drops": loop.drops,
            "gate": dict(station.port.gate.counts),
            "sent": station.seq,
            # what this process produced for the recording, by its own counters: the file must hold exactly these
            "produced": {f"{role.out_dir}/sent": station.seq, f"state/{name}": loop.rows},
            "outbox": outbox.stats() | {"failure": repr(outbox.failure) if outbox.failure else None},
            "clock_offset_ns": loop.offset,
            "clock_rtt_ns": sync.estimate.rtt_ns if sync.estimate else None,
            "scheduling": f"SCHED_FIFO {cfg.rt_priority}" if not rt else f"normal ({rt})",
            "recorded": recorded,
            "log": {"published": logs_out.published, "dropped": logs_out.dropped()},  # its records on log/<role>
        }
        lp = summary["loop"]
        log.info(  # while the session is open: the closing line goes to the recording too, when the recorder is still there
            f"{lp['ticks']} ticks, late {lp['late_ticks']} ({lp['late_share']:.2%}), missed {lp['missed_deadlines']}, "
            f"lateness p50/p99/max {lp['lateness_us_p50']:.0f}/{lp['lateness_us_p99']:.0f}/{lp['lateness_us_max']:.0f} µs, "
            f"body p50/p99 {lp['body_us_p50']:.0f}/{lp['body_us_p99']:.0f} µs, drops {loop.drops or 'none'}"
        )
    sys.setswitchinterval(switch)
    if cfg.summary_json:
        cfg.summary_json.write_text(strict_json.dumps(summary), encoding="utf-8")
    return 0
