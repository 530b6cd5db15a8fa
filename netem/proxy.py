"""``wavetele netem``: the network-impairment proxy between each direction's sent and recv keys.

The command's description (its ``--help``) and flags: ``proxy_args``.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import resource
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import msgpack
import zenoh
from wavetele.common.config import ConfigError, load_toml
from wavetele.common.histogram import Histogram
from wavetele.common.keys import SessionKeys, suffix_of
from wavetele.common.network import NetworkConfig
from wavetele.common.scenario import load_scenario
from wavetele.netem.control import apply_update, get_config, set_config
from wavetele.netem.core import DIRECTIONS, TRUTH_FIELDS, Copy, Netem, Pair, TruthRecord
from wavetele.netem.proxy_args import POLL_MIN_US, POLL_US, SPIN_US, SWITCH_INTERVAL_US
from wavetele.netem.scheduler import ReleaseScheduler, WallClock
from wavetele.netem.tc_words import apply_impairment_args, clauses_of
from zenoh.handlers import FifoChannel

from wavetele import __version__
from wavetele.kit import strict_json
from wavetele.kit.logs import publish_logs
from wavetele.kit.outbox import BatchOutbox
from wavetele.kit.realtime import make_io_realtime
from wavetele.kit.record_barrier import RECORD_WAIT_S, RecorderWatch, wait_until_recorded
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import (
    declare_data_publisher,
    declare_record_publisher,
    declare_wave_publisher,
    open_session,
    zenoh_config,
)

log = logging.getLogger(__name__)  # through wavetele.kit.logs: queued, written by its own thread

__all__ = ["ProxyConfig", "default_pairs", "format_summary", "parse_pair", "run"]

QUEUE_SAMPLES = 100_000  # Zenoh-side queue per pair (100 s at 1 kHz): a full one would block Zenoh's thread
MAX_QUEUED_NS = 1_000_000_000  # an ingress stamp older than this (or in the future) is not trusted
TRUTH_MAX_RECORDS = 120_000  # truth rows that may wait for a stalled recorder: 60 s of a 1 kHz run's two directions
TRUTH_CLOSE_S = 8.0  # at the stop, how long the outbox may take to hand its last batches over


@dataclass(frozen=True)
class ProxyConfig:
    """Everything ``run`` needs besides the Zenoh configuration."""

    network: NetworkConfig  # the impairments, with the seed in force
    session: str  # keys live under wavetele/<session>/
    pairs: tuple[Pair, ...]  # source key → direction's link → target key
    epoch_ns: int | None = None  # wall-clock ns of t = 0 of the delay profiles (None: when the proxy starts)
    max_bytes: int = 65536  # larger payloads are dropped (fate too-large)
    drain: bool = False  # at stop, release what is in flight at its due time instead of dropping it
    spin_us: float = SPIN_US  # the release thread spins this long before each due time
    poll_us: float = POLL_US  # and takes arrivals at least this often between releases (more often for short leads)
    switch_interval_us: float = SWITCH_INTERVAL_US  # sys.setswitchinterval while running
    rt_priority: int = 0  # SCHED_FIFO priority of the release thread (0: normal scheduling)
    report_period_s: float = 1.0  # meta and state publication period
    summary_json: Path | None = None  # also write the exit summary (with what netem produced for the recording) here


def default_pairs(keys: SessionKeys) -> tuple[Pair, ...]:
    """m2s/sent → forward → m2s/recv and s2m/sent → backward → s2m/recv."""
    return (Pair("forward", keys.sent("m2s"), keys.recv("m2s")), Pair("backward", keys.sent("s2m"), keys.recv("s2m")))


def _key_expr(text: str, what: str, spec: str) -> zenoh.KeyExpr:
    try:
        return zenoh.KeyExpr(text)
    except zenoh.ZError as exc:
        raise ConfigError("--pair", spec, f"{what} {text!r} is not a key expression: {str(exc).split(' at ')[0]}") from None


def parse_pair(spec: str) -> Pair:
    """``DIR:FROM=TO``, e.g. ``forward:lab/a/out=lab/b/in``; TO must be a plain key (no wildcards)."""
    direction, sep, rest = spec.partition(":")
    source, sep2, target = rest.partition("=")
    if not (sep and sep2 and source and target):
        raise ConfigError("--pair", spec, "expected DIR:FROM=TO, e.g. forward:wavetele/x/m2s/sent=wavetele/x/m2s/recv")
    if direction not in DIRECTIONS:
        raise ConfigError("--pair", spec, f"direction {direction!r} is not allowed; choose one of {', '.join(DIRECTIONS)}")
    _key_expr(source, "FROM", spec)
    _key_expr(target, "TO", spec)
    if any(c in target for c in "*$"):
        raise ConfigError("--pair", spec, f"TO {target!r} must be a plain key, without wildcards")
    return Pair(direction, source, target)


def _check_loops(pairs: tuple[Pair, ...], keys: SessionKeys) -> None:
    """A source matching anything the proxy publishes would feed it its own output forever."""
    outputs = [p.target for p in pairs] + [keys.truth, keys.netem_state, keys.meta("netem")]
    for inp in pairs:
        for out in outputs:
            if zenoh.KeyExpr(out).intersects(zenoh.KeyExpr(inp.source)):
                raise ConfigError(
                    "--pair",
                    f"{inp.direction}:{inp.source}={inp.target}",
                    f"its FROM matches {out!r}, which the proxy publishes: it would re-send its own output",
                )


_PUT = zenoh.SampleKind.PUT


class _Proxy:
    """The Zenoh side of a running proxy: arrivals, release, control, reports.

    Arrivals wait in Zenoh's own queues (FIFO channel handlers, filled by Zenoh's threads
    without the GIL) and are taken by the release thread between releases; their arrival time
    is the timestamp Zenoh gives a sample on ingress (timestamping is on in this session), so
    it does not depend on when Python gets to them.
    """

    def __init__(self, cfg: ProxyConfig, session: zenoh.Session, clock: WallClock, epoch_ns: int):
        self.cfg = cfg
        self.keys = SessionKeys(cfg.session)
        self.session = session
        self.now = clock.now_ns
        self.epoch_ns = epoch_ns
        self.started_ns = self.now()
        self.errors = 0
        self.foreign_stamps = 0  # samples without our ingress timestamp: stamped when taken instead
        self.wake_lateness = Histogram()  # start of each release batch after the earliest due time in it (ns)
        self._zid = str(session.zid())
        self._stamp_id: Any = None  # our TimestampId once seen: compared as an object, not a string, per sample
        self._error_kinds: set[str] = set()
        self._control_lock = threading.Lock()
        self._truth_pub = declare_record_publisher(session, self.keys.truth)
        self._recorder = RecorderWatch(session, self.keys)
        self._truth_out = BatchOutbox(
            self._truth_pub.put, TRUTH_FIELDS, max_records=TRUTH_MAX_RECORDS, name="netem-outbox", ready=self._recorder
        )
        self.truth_records = 0  # produced, by this proxy's own count (the release thread only)
        self._state_pub = declare_data_publisher(session, self.keys.netem_state)
        self._meta_pub = declare_data_publisher(session, self.keys.meta("netem"))
        self._outs = {p.target: declare_wave_publisher(session, p.target) for p in cfg.pairs}
        self._poll_max_ns = round(cfg.poll_us * 1e3)
        self._poll_min_ns = min(self._poll_max_ns, round(POLL_MIN_US * 1e3))
        self.scheduler: ReleaseScheduler[Copy] = ReleaseScheduler(
            self._release,
            self.now,
            poll=self._poll,
            spin_ns=round(cfg.spin_us * 1e3),
            poll_ns=self._poll_min_ns,
            rt_priority=cfg.rt_priority,
        )
        self.netem = Netem(
            cfg.network,
            epoch_ns=epoch_ns,
            schedule=self.scheduler.push,
            truth=self._truth,
            max_bytes=cfg.max_bytes,
            session=cfg.session,
        )
        self._subs: list[zenoh.Subscriber] = []
        self._queues: list[tuple[Pair, str, Any]] = []  # (pair, its key if exact else "", the subscriber's FIFO handler)
        self._books: deque[tuple[Copy, int]] = deque()  # released copies and their release times

    def start(self) -> None:
        """Listen, then release; the liveliness token last, so whoever sees it is served."""
        for p in self.cfg.pairs:
            sub = self.session.declare_subscriber(p.source, FifoChannel(QUEUE_SAMPLES))
            self._subs.append(sub)
            self._queues.append((p, "" if any(c in p.source for c in "*$") else p.source, sub.handler))
        self._truth_out.start()
        self.scheduler.start()
        self._queryable = self.session.declare_queryable(self.keys.netem_control, self._on_query)
        self._token = self.session.liveliness().declare_token(self.keys.alive("netem"))

    def stop(self, *, drain: bool) -> None:
        """Stop listening; admit what had arrived; then drain or drop what is in flight."""
        for sub in self._subs:
            sub.undeclare()  # the queue keeps what it holds
        self.netem.abandoned(self.scheduler.stop(drain=drain))
        self.truth_flushed = self._truth_out.close(TRUTH_CLOSE_S)

    def _truth(self, record: TruthRecord) -> None:
        self.truth_records += 1
        self._truth_out.row(record)  # a tuple in TRUTH_FIELDS order

    def _release(self, batch: list[Copy]) -> None:
        """Hand every due copy to Zenoh; the books (truth, histograms) wait for ``_poll``.

        ``wake_lateness`` books how late the thread began each release, apart from how long a burst takes
        to leave: when a delay falls faster than real time, a thousand copies can be due in the same ms."""
        now, outs, books = self.now, self._outs, self._books
        if batch:
            self.wake_lateness.add(now() - min(c.due_ns for c in batch))
        for c in batch:
            books.append((c, now()))
            outs[c.pair.target].put(c.payload)

    def _poll(self, deadline_ns: int) -> bool:
        """Until ``deadline_ns``: the books of released copies, then arrivals, one per pair in turn.
        True if work is left."""
        now, books, released, arrive = self.now, self._books, self.netem.released, self.netem.arrive
        while books:
            if now() >= deadline_ns:
                return True
            released(*books.popleft())
        while True:
            took = False
            for pair, key, queue in self._queues:
                if now() >= deadline_ns:
                    return True
                try:
                    sample = queue.try_recv()
                except zenoh.ZError:  # closed and empty: we stopped listening
                    continue
                if sample is None:
                    continue
                took = True
                try:
                    if sample.kind == _PUT:
                        arrive(pair, key or str(sample.key_expr), sample.payload.to_bytes(), self._arrival_ns(sample))
                except Exception as exc:  # never let one packet take the proxy down: count and report once per kind
                    self._error(exc)
            if not took:
                self._adapt_poll()
                return False

    def _adapt_poll(self) -> None:
        """Look for arrivals every half of the shortest recent lead (due − arrival), within the bounds: a packet
        taken by then is still ahead of its due time, and every look costs a wake-up (the lead is unknown
        before the first delivery: the shortest interval)."""
        lead = self.netem.min_lead_ns()
        interval = self._poll_min_ns if lead is None else lead // 2
        self.scheduler.poll_ns = min(self._poll_max_ns, max(self._poll_min_ns, interval))

    def _arrival_ns(self, sample: zenoh.Sample) -> int:
        """Zenoh's ingress timestamp moved onto our clock (it is the wall clock: the current
        wall − monotonic offset maps it, so a clock step cannot shift it); now if it has none."""
        now = self.now()
        ts = sample.timestamp
        stamp_id = None if ts is None else ts.get_id()
        if stamp_id is not None and stamp_id != self._stamp_id and str(stamp_id) == self._zid:
            self._stamp_id = stamp_id
        if stamp_id is not None and stamp_id == self._stamp_id:
            t = ts.get_time_as_ntp64().as_nanos() - (time.time_ns() - now)
            if now - MAX_QUEUED_NS < t <= now:
                return t
        self.foreign_stamps += 1
        return now

    def _error(self, exc: Exception) -> None:
        self.errors += 1
        kind = type(exc).__name__
        if kind not in self._error_kinds:
            self._error_kinds.add(kind)
            log.error("%s (counted, further ones of this kind not shown)", kind, exc_info=exc)

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            with self._control_lock:
                if payload.strip():
                    new = apply_update(self.netem.net, payload)
                    self.netem.reconfigure(new)
                    log.info("configuration updated by %s → %s", payload.decode("utf-8", "replace"), self.netem.config_hash)
                text = json.dumps(self.netem.config_dict)
            query.reply(self.keys.netem_control, text)
        except ConfigError as exc:
            query.reply_err(str(exc))
        except Exception as exc:
            self._error(exc)
            query.reply_err(f"internal error: {exc}")

    def meta(self) -> dict[str, Any]:
        netem = self.netem
        return {
            "role": "netem",
            "session": self.cfg.session,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "version": __version__,
            "seed": netem.net.seed,
            "config_hash": netem.config_hash,
            "config": netem.config_dict,
            "epoch_ns": self.epoch_ns,
            "pairs": [{"dir": p.direction, "from": p.source, "to": p.target} for p in self.cfg.pairs],
            "clock": "monotonic_ns mapped to time_ns at start",
            "t_ns": self.now(),
        }

    def state(self) -> dict[str, Any]:
        now = self.now()
        return {
            "t_ns": now,
            "uptime_s": (now - self.started_ns) / 1e9,
            "config_hash": self.netem.config_hash,
            "errors": self.errors,
            "foreign_stamps": self.foreign_stamps,
            "truth_records": self.truth_records,
            "truth_outbox": self._truth_out.stats(),
            "wake_lateness_us": self.wake_lateness.summary(1e-3),
            "directions": self.netem.summary(),
        }

    def report(self) -> None:
        self._meta_pub.put(msgpack.packb(self.meta()))
        self._state_pub.put(msgpack.packb(self.state()))

    def wait_until_recorded(self) -> str:
        """At the end, before the session closes: until the recorder has everything netem published."""
        return wait_until_recorded(self.session, self.keys, self._meta_pub, self.meta(), timeout_s=RECORD_WAIT_S)


def run(cfg: ProxyConfig, conf: zenoh.Config) -> int:
    """Run the proxy until SIGINT/SIGTERM (a second one exits at once); prints the summary; 0 on a clean stop."""
    switch = sys.getswitchinterval()
    sys.setswitchinterval(cfg.switch_interval_us / 1e6)
    clock = WallClock()
    epoch_ns = cfg.epoch_ns if cfg.epoch_ns is not None else clock.now_ns()
    conf.insert_json5("timestamping/enabled", "true")  # Zenoh stamps each sample on ingress: the arrival time
    make_io_realtime(cfg.rt_priority)  # refused or not, the release thread's own call reports it
    try:
        with (
            GracefulStop("netem") as stop,
            open_session(conf) as session,
            publish_logs(session, SessionKeys(cfg.session).log("netem"), "netem"),
        ):
            proxy = _Proxy(cfg, session, clock, epoch_ns)
            proxy.start()
            gc.freeze()  # what exists now is permanent: full collections no longer walk it
            log.info(_banner(proxy))
            while not stop.is_set():
                if not proxy.scheduler.running:
                    log.error("the release thread failed", exc_info=proxy.scheduler.failure)
                    return 1
                proxy.report()
                stop.event.wait(cfg.report_period_s)
            proxy.stop(drain=cfg.drain)
            proxy.report()
            recorded = proxy.wait_until_recorded()
            state = proxy.state()
            print(format_summary(state, drained=cfg.drain), flush=True)
            if cfg.summary_json:
                cfg.summary_json.write_text(strict_json.dumps(summary_of(proxy, state, recorded)), encoding="utf-8")
            log.info("recorder %s", recorded)
    finally:
        sys.setswitchinterval(switch)
    return 0


def summary_of(proxy: _Proxy, state: dict[str, Any], recorded: str) -> dict[str, Any]:
    """The exit summary: the state, the CPU used, and what netem produced for the recording by its own counters."""
    directions = state["directions"]
    produced = {"netem/truth": proxy.truth_records}
    for pair in proxy.cfg.pairs:
        produced[suffix_of(pair.target)] = directions[pair.direction]["fates"]["delivered"]
    r = resource.getrusage(resource.RUSAGE_SELF)
    return {
        **state,
        "role": "netem",
        "produced": produced,
        "cpu_s": r.ru_utime + r.ru_stime,
        "recorded": recorded,
        "truth_flushed": proxy.truth_flushed,
    }


def _banner(proxy: _Proxy) -> str:
    net = proxy.netem.net
    pairs = "; ".join(f"{p.direction}: {p.source} → {p.target}" for p in proxy.cfg.pairs)
    if proxy.cfg.rt_priority:
        rt = proxy.scheduler.rt_error
        pairs += (
            f"; release thread: {'normal scheduling (SCHED_FIFO ' + rt + ')' if rt else f'SCHED_FIFO {proxy.cfg.rt_priority}'}"
        )
    return f"session {proxy.cfg.session}, seed {net.seed}, config {proxy.netem.config_hash}, epoch_ns {proxy.epoch_ns}; {pairs}"


def format_summary(state: dict[str, Any], *, drained: bool) -> str:
    """The exit summary: counts per fate, applied delay and release lateness, per direction."""
    fates = list(next(iter(state["directions"].values()))["fates"])
    lines = [
        f"netem summary: {state['uptime_s']:.1f} s, config {state['config_hash']}, errors {state['errors']}, "
        f"in flight at exit {'drained' if drained else 'dropped (fate shutdown)'}",
        f"{'direction':<10}{'packets':>9}"
        + "".join(f"{f:>11}" for f in fates)
        + "   applied delay ms p50/p99/max   lateness µs p50/p99/max   model µs p50/p99",
    ]
    for d, s in state["directions"].items():
        a, late, m = s["applied_delay_s"], s["lateness_us"], s["model_us"]
        lines.append(
            f"{d:<10}{s['packets']:>9}"
            + "".join(f"{s['fates'][f]:>11}" for f in fates)
            + f"   {a['p50'] * 1e3:8.3f}/{a['p99'] * 1e3:.3f}/{a['max'] * 1e3:.3f}"
            + f"   {late['p50']:8.1f}/{late['p99']:.1f}/{late['max']:.1f}   {m['p50']:6.1f}/{m['p99']:.1f}"
        )
    return "\n".join(lines)


def _network_from_args(args: argparse.Namespace) -> NetworkConfig:
    """The [network] of --scenario (seed: its own, else run.seed, as the simulator), or --config; then the
    one-line impairments (--delay, --loss, …) and --seed."""
    if args.scenario:
        sc = load_scenario(args.scenario)
        net = replace(sc.network, seed=sc.network.seed or sc.run.seed)
    elif args.config:
        net = load_toml(NetworkConfig, args.config)
    else:
        net = NetworkConfig()
    net = apply_impairment_args(net, args)  # --delay, --loss, … (tc-netem's words) on top
    if args.seed is not None:
        if args.seed < 0:
            raise ConfigError("--seed", str(args.seed), "must be ≥ 0")
        net = replace(net, seed=args.seed)
    return net


def proxy_config(args: argparse.Namespace) -> ProxyConfig:
    """The proxy configuration from the command line (``ConfigError`` on bad input)."""
    keys = SessionKeys(args.session)
    pairs = tuple(parse_pair(s) for s in args.pair) if args.pair else default_pairs(keys)
    _check_loops(pairs, keys)
    if not 0 <= args.rt_priority <= 99:
        raise ConfigError("--rt-priority", str(args.rt_priority), "must be 0 (off) or a SCHED_FIFO priority 1–99")
    for name, value in (
        ("--max-bytes", args.max_bytes),
        ("--poll-us", args.poll_us),
        ("--switch-interval-us", args.switch_interval_us),
    ):
        if value <= 0:
            raise ConfigError(name, str(value), "must be positive")
    if args.spin_us < 0:
        raise ConfigError("--spin-us", str(args.spin_us), "must be ≥ 0 (0: no spinning)")
    return ProxyConfig(
        network=_network_from_args(args),
        session=args.session,
        pairs=pairs,
        epoch_ns=args.epoch_ns,
        max_bytes=args.max_bytes,
        drain=args.drain,
        spin_us=args.spin_us,
        poll_us=args.poll_us,
        switch_interval_us=args.switch_interval_us,
        rt_priority=args.rt_priority,
        summary_json=args.summary_json,
    )


def run_cli(args: argparse.Namespace) -> int:
    conf = zenoh_config(args)
    if args.get_config or args.set is not None:
        if clauses_of(args):
            flags = ", ".join(flag for flag, _ in clauses_of(args))
            raise ConfigError(flags, "", "configures the proxy being started; change a running one with --set JSON")
        return _client(args, conf)
    return run(proxy_config(args), conf)


def _client(args: argparse.Namespace, conf: zenoh.Config) -> int:
    key = SessionKeys(args.session).netem_control
    with open_session(conf) as session:
        try:
            result = get_config(session, key) if args.get_config else set_config(session, key, args.set)
        except TimeoutError as exc:
            log.error("%s", exc)
            return 1
    print(json.dumps(result, indent=2))
    return 0
