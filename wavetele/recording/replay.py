"""``wavetele replay FILE``: publish recorded samples onto Zenoh again, with their original spacing.

The command's description (its ``--help``) and flags: ``replay_args``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.kit import strict_json
from wavetele.kit.logs import publish_logs
from wavetele.kit.pacing import Clock, Pacer, sleep_until_monotonic
from wavetele.kit.record_barrier import RECORD_WAIT_S, wait_until_recorded
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import declare_data_publisher, declare_wave_publisher, open_session, zenoh_config
from wavetele.recording.layout import kind_of, session_of
from wavetele.recording.reader import Recording, select_topics

log = logging.getLogger(__name__)  # through wavetele.kit.logs: queued, written by its own thread

__all__ = ["ReplayConfig", "ReplayReport", "load_schedule", "remap_key", "run"]

NEVER_REPLAYED = ("meta/record", "meta/replay")  # the recorder's and an earlier replay's own meta
TOKENS = ("alive/*",)  # liveliness records: replayed as tokens with --tokens
MAX_TIMING_SAMPLES = 5_000_000  # timing errors kept for the report (a looping replay runs forever)


@dataclass(frozen=True)
class ReplayConfig:
    file: Path
    order: str = "log"  # "log": receive times; "publish": the senders' own stamps
    rate: float = 1.0  # speed factor: 2 = twice as fast
    start_s: float = 0.0  # skip this much from the start of the recording
    duration_s: float | None = None  # replay only this much (recording time)
    loop: bool = False  # start over at the end, until stopped
    keys: tuple[str, ...] = ()  # only keys matching these globs (all if empty)
    exclude: tuple[str, ...] = ()  # and none of these
    remap: tuple[tuple[str, str], ...] = ()  # key prefix FROM → TO, first match wins
    tokens: bool = False  # recreate the recorded liveliness tokens (alive/*) at their times
    start_paused: bool = False  # wait for Enter or SIGUSR1 before the first sample
    wait_subscribers_s: float = 0.0  # wait up to this long for a subscriber on every key before starting
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.order not in ("log", "publish"):
            raise ConfigError("--order", self.order, "must be log or publish")
        if not (self.rate > 0 and np.isfinite(self.rate)):
            raise ConfigError("--rate", str(self.rate), "must be a positive number")
        if self.start_s < 0:
            raise ConfigError("--start-offset", str(self.start_s), "must be ≥ 0")
        if self.duration_s is not None and self.duration_s <= 0:
            raise ConfigError("--playback-duration", str(self.duration_s), "must be positive")


@dataclass
class ReplayReport:
    messages: int
    keys: int
    loops: int
    wall_s: float
    span_s: float  # recording time covered by one pass
    achieved_rate: float  # messages per wall-clock second
    intended_rate: float  # messages per second the schedule asked for
    error_us_p50: float
    error_us_p99: float
    error_us_max: float
    stopped_by: str
    recorded: str  # per session replayed into: did its recorders confirm the end (wavetele.kit.record_barrier)

    def line(self) -> str:
        return (
            f"replay: {self.messages} messages on {self.keys} keys in {self.wall_s:.2f} s ({self.loops} pass(es)): "
            f"{self.achieved_rate:.0f} msg/s (schedule {self.intended_rate:.0f}); timing error p50 {self.error_us_p50:.1f} µs, "
            f"p99 {self.error_us_p99:.1f} µs, max {self.error_us_max:.0f} µs; recorded: {self.recorded}"
        )


def remap_key(key: str, rules: tuple[tuple[str, str], ...]) -> str:
    for old, new in rules:
        if key.startswith(old):
            return new + key[len(old) :]
    return key


def parse_remap(items: list[str]) -> tuple[tuple[str, str], ...]:
    rules = []
    for item in items:
        old, sep, new = item.partition("=")
        if not sep or not old or not new:
            raise ConfigError("--remap", item, "expected FROM=TO, e.g. wavetele/run1/=wavetele/replay1/")
        rules.append((old, new))
    return tuple(rules)


def load_schedule(cfg: ReplayConfig) -> tuple[list[tuple[int, str, bytes]], float]:
    """The selected samples as (time ns from the first, output key, payload) in replay order, and one pass's span in s."""
    rec = Recording(cfg.file)
    topics = select_topics(rec.channels, list(cfg.keys) or None, (*cfg.exclude, *NEVER_REPLAYED, *(() if cfg.tokens else TOKENS)))
    if not topics:
        have = ", ".join(c.key for c in rec.channels.values())
        raise ConfigError("--keys", " ".join(cfg.keys) or "(all)", f"selects no channel of {cfg.file}; channels: {have}")
    # what the file stores goes out as stored (batches as batches, so a recorder downstream writes the same bytes);
    # the wave keys it holds only inside batches go out one packet at a time, as the live processes expect them
    stored = set(rec.stored_topics)
    messages = [*rec.stored([t for t in topics if t in stored]), *rec.raw([t for t in topics if t not in stored])]
    rows = sorted((((m.log_ns if cfg.order == "log" else m.publish_ns), m.topic, m.data) for m in messages), key=lambda r: r[0])
    if not rows:
        return [], 0.0
    t0 = rows[0][0] + round(cfg.start_s * 1e9)
    t1 = None if cfg.duration_s is None else t0 + round(cfg.duration_s * 1e9)
    out_keys: dict[str, str] = {}
    for t in topics:
        out = remap_key(t, cfg.remap)
        try:
            zenoh.KeyExpr(out)
        except Exception as exc:  # zenoh raises its own error type for a malformed key
            raise ConfigError("--remap", out, f"not a valid key expression: {exc}") from None
        out_keys[t] = out
    sel = [(t - t0, out_keys[topic], data) for t, topic, data in rows if t >= t0 and (t1 is None or t < t1)]
    span = (sel[-1][0] / 1e9) if sel else 0.0
    return sel, span


class _Monotonic(Clock):
    """Deadlines on the monotonic clock: a wall-clock step must not stretch or squeeze the replay."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        sleep_until_monotonic(deadline_ns)


def _token_switch(zs: zenoh.Session, key: str, tokens: dict[str, zenoh.LivelinessToken]):
    """A replayed liveliness record: declare the token (alive) or undeclare it (gone)."""

    def put(data: bytes) -> None:
        old = tokens.pop(key, None)
        if old is not None:
            old.undeclare()
        if json.loads(data).get("alive"):
            tokens[key] = zs.liveliness().declare_token(key)

    return put


def _replay_logs(zs: zenoh.Session, keys: list[str]):
    """Its own records on ``log/replay`` of the first session it replays into (none if it replays no session's keys)."""
    for name in sorted({s for s in map(session_of, keys) if s is not None}):
        try:
            return publish_logs(zs, SessionKeys(name).log("replay"), "replay")
        except ValueError:  # remapped to a key that is not a session's
            continue
    return contextlib.nullcontext()


def _wait_to_start(stop: GracefulStop, say) -> None:
    go = threading.Event()
    previous = signal.signal(signal.SIGUSR1, lambda *_: go.set())
    try:
        how = "press Enter or " if sys.stdin.isatty() else ""
        say(f"paused; {how}send SIGUSR1 to start (kill -USR1 {os.getpid()})")
        if sys.stdin.isatty():
            threading.Thread(target=lambda: (sys.stdin.readline(), go.set()), daemon=True).start()
        while not go.wait(0.05) and not stop.is_set():
            pass
    finally:
        signal.signal(signal.SIGUSR1, previous)


def run(cfg: ReplayConfig, zconf: zenoh.Config) -> ReplayReport:
    """Replay until the schedule ends (or forever with ``loop``) or a signal stops it."""
    schedule, span = load_schedule(cfg)
    say = log.info
    keys = sorted({k for _, k, _ in schedule})
    errors: list[int] = []
    sent = loops = 0
    tokens: dict[str, zenoh.LivelinessToken] = {}
    with (
        GracefulStop("replay") as stop,
        open_session(zconf) as zs,
        _replay_logs(zs, keys),
    ):
        pubs = {
            k: (declare_wave_publisher if kind_of(k) == "wave" else declare_data_publisher)(zs, k)
            for k in keys
            if kind_of(k) != "alive"
        }
        if cfg.wait_subscribers_s > 0:
            deadline = time.monotonic() + cfg.wait_subscribers_s
            while not all(p.matching_status for p in pubs.values()) and time.monotonic() < deadline and not stop.is_set():
                time.sleep(0.005)
            unmatched = [k for k, p in pubs.items() if not p.matching_status]
            if unmatched:
                say(f"no subscriber yet for {len(unmatched)} key(s) (e.g. {unmatched[0]}); starting anyway")
        if cfg.start_paused:
            _wait_to_start(stop, say)
        say(f"{len(schedule)} samples on {len(keys)} keys, {span:.2f} s at rate {cfg.rate:g}")
        pacer = Pacer(1, _Monotonic())
        clock = pacer.clock
        # one pass lasts its span plus one mean spacing, so a loop keeps the rhythm across the seam
        period_ns = round(span * 1e9 + (span * 1e9 / max(1, len(schedule) - 1)))
        started = clock.now_ns() + 1_000_000
        put = {k: pubs[k].put if k in pubs else _token_switch(zs, k, tokens) for k in keys}
        while schedule and not stop.is_set():
            base = started + round(loops * period_ns / cfg.rate)
            for t, key, data in schedule:
                deadline = base + round(t / cfg.rate)
                now = pacer.wait_until(deadline)
                put[key](data)
                if len(errors) < MAX_TIMING_SAMPLES:
                    errors.append(now - deadline)
                sent += 1
                if stop.is_set():
                    break
            loops += 1
            if not cfg.loop:
                break
        wall = (clock.now_ns() - started) / 1e9
        recorded = _wait_for_recorders(zs, keys)
        for entity in (*pubs.values(), *tokens.values()):
            entity.undeclare()
    err_us = np.array(errors or [0], dtype=float) / 1e3
    p50, p99 = np.percentile(err_us, [50, 99])
    return ReplayReport(
        messages=sent,
        keys=len(keys),
        loops=loops,
        wall_s=wall,
        span_s=span,
        achieved_rate=sent / wall if wall > 0 else 0.0,
        intended_rate=(len(schedule) - 1) / (span / cfg.rate) if span > 0 else 0.0,
        error_us_p50=float(p50),
        error_us_p99=float(p99),
        error_us_max=float(err_us.max()),
        stopped_by=stop.signal_name or "end",
        recorded=recorded,
    )


def _wait_for_recorders(zs: zenoh.Session, keys: list[str]) -> str:
    """A final ``meta/replay`` into each wavetele session among ``keys``, confirmed by its recorders."""
    sessions = sorted({s for s in map(session_of, keys) if s is not None})
    outcomes = []
    for name in sessions:
        try:
            session_keys = SessionKeys(name)
        except ValueError:  # remapped to a key that is not a session's: nothing records it as one
            continue
        pub = declare_data_publisher(zs, session_keys.meta("replay"))
        meta = {"role": "replay", "session": name, "pid": os.getpid()}
        outcomes.append(f"{name} {wait_until_recorded(zs, session_keys, pub, meta, timeout_s=RECORD_WAIT_S)}")
        pub.undeclare()
    return ", ".join(outcomes) or "no session"


def main(args: argparse.Namespace) -> int:
    cfg = ReplayConfig(
        file=args.file,
        order=args.order,
        rate=args.rate,
        start_s=args.start,
        duration_s=args.duration,
        loop=args.loop,
        keys=tuple(args.keys),
        exclude=tuple(args.exclude),
        remap=parse_remap(args.remap),
        tokens=args.tokens,
        start_paused=args.start_paused,
        wait_subscribers_s=args.wait_subscribers,
        quiet=args.quiet,
    )
    report = run(cfg, zenoh_config(args))
    print(report.line())
    if args.report:
        args.report.write_text(strict_json.dumps(report.__dict__, indent=1), encoding="utf-8")
    return 0
