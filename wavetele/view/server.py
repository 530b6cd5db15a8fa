"""``wavetele view``: a session's batched telemetry on a Foxglove WebSocket server, from a process of its own.

Its own process because it is not on the real-time path and must not share a GIL with a loop
(as the recorder: NOTES); ``wavetele run --view`` starts it beside the others and counts its CPU.
Zenoh's threads put each sample in a bounded ring (``RingChannel``: the oldest goes when it is
full) without running Python, so a view that falls behind loses view rows, never a station's time
and never the recorder's batches; the main thread drains the rings every 20 ms, turns batches into
decimated JSON messages (``wavetele.view.feed``) and logs them on ``foxglove-sdk`` channels, which
send them to every connected client that subscribed.

The command's description (its ``--help``) and flags: ``server_args``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import foxglove
import zenoh
from zenoh.handlers import RingChannel

from wavetele.analysis.foxglove_layout import layout
from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.kit import strict_json
from wavetele.kit.cpu import own_cpu_seconds
from wavetele.kit.logs import STDOUT, publish_logs
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import open_session, zenoh_config
from wavetele.view.feed import LiveFeed, LiveMessage, level_of
from wavetele.view.logs import LogTail
from wavetele.view.server_args import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_RATE_HZ

log = logging.getLogger(__name__)  # through wavetele.kit.logs: queued, written by its own thread

__all__ = ["ViewConfig", "run", "session_layout"]

DRAIN_S = 0.02  # how often the rings are emptied: one station batch each
LOGS_S = 0.25  # how often the log files are read
RING = 512  # samples a ring holds per subscription: ~5 s of one key expression's batches


@dataclass(frozen=True)
class ViewConfig:
    session: str  # view wavetele/<session>/…
    host: str = DEFAULT_HOST  # the address the WebSocket server binds
    port: int = DEFAULT_PORT  # its port (0: any free one)
    rate_hz: float = DEFAULT_RATE_HZ  # rows per second per station (and per netem direction and fate)
    layout: Path | None = None  # write the session's Foxglove layout here
    logs: Path | None = None  # follow every *.log in this folder (wavetele run's logs/)
    duration_s: float | None = None  # stop by itself after this long (None: until a signal)
    summary_json: Path | None = None
    quiet: bool = False

    def __post_init__(self) -> None:
        if not self.rate_hz > 0 or not math.isfinite(self.rate_hz):
            raise ConfigError("--rate-hz", str(self.rate_hz), "must be a positive number")
        if not 0 <= self.port <= 65535:
            raise ConfigError("--port", str(self.port), "must be 0–65535 (0: any free port)")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError("--duration", str(self.duration_s), "must be positive")


def session_layout(feed: LiveFeed) -> dict:
    """The Foxglove layout of the session (``foxglove_layout.layout``), expanded by the state schemas seen so far."""
    props = {t.rsplit("/", 1)[-1]: s["properties"] for t, s in feed.schemas.items() if t.rsplit("/", 2)[-2] == "state"}
    return layout(feed.session, props)


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class _Publisher:
    """The SDK's channels, one per topic, made at the topic's first message with the feed's schema for it."""

    def __init__(self, feed: LiveFeed, context: foxglove.Context):
        self.feed = feed
        self.context = context
        self.channels: dict[str, foxglove.Channel] = {}

    def __call__(self, messages: list[LiveMessage]) -> None:
        for m in messages:
            ch = self.channels.get(m.topic)
            if ch is None:
                ch = self.channels[m.topic] = foxglove.Channel(m.topic, schema=self.feed.schemas[m.topic], context=self.context)
            ch.log(json.dumps(m.value, separators=(",", ":"), allow_nan=False).encode(), log_time=m.log_ns)


def run(cfg: ViewConfig, zconf: zenoh.Config) -> int:
    """Serve until a signal (or ``duration_s``); returns the exit code."""
    keys = SessionKeys(cfg.session)
    feed = LiveFeed(cfg.session, cfg.rate_hz)

    def say(msg: str) -> None:  # its start and summary lines always went to stdout
        log.info(msg, extra=STDOUT)

    context = foxglove.Context()
    publish = _Publisher(feed, context)
    tail = LogTail(cfg.logs, skip=("view",)) if cfg.logs is not None else None
    try:
        server = foxglove.start_server(
            name=f"wavetele {cfg.session}", host=cfg.host, port=cfg.port, context=context, session_id=cfg.session
        )
    except Exception as exc:  # the SDK raises its own error for a port in use or an address it cannot bind
        raise ConfigError(
            "--port", f"{cfg.host}:{cfg.port}", f"cannot serve there ({exc}); choose another --port (0: any free one)"
        ) from None
    port = server.port
    started = time.monotonic()
    layout_written: dict | None = None
    schemas_seen = -1
    try:
        with GracefulStop("view") as stop, open_session(zconf) as zs, publish_logs(zs, keys.log("view"), "view"):
            subs = {k: zs.declare_subscriber(k, RingChannel(RING)) for k in keys.recorded}
            alive = zs.liveliness().declare_subscriber(keys.alive_all, RingChannel(RING), history=True)
            token = zs.liveliness().declare_token(keys.alive("view"))
            say(
                f"view: {cfg.session} on ws://{cfg.host}:{port} (Foxglove: Open connection → Foxglove WebSocket), "
                f"{cfg.rate_hz:g} rows/s per station" + (f"; layout {cfg.layout}" if cfg.layout else "")
            )
            end = math.inf if cfg.duration_s is None else started + cfg.duration_s

            def drain(logs: bool) -> None:
                for sub in subs.values():
                    while (sample := sub.handler.try_recv()) is not None:
                        if sample.kind == zenoh.SampleKind.PUT:
                            publish(feed.sample(str(sample.key_expr), time.time_ns(), sample.payload.to_bytes()))
                while (sample := alive.handler.try_recv()) is not None:
                    publish(feed.alive(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.time_ns()))
                if logs and tail is not None:
                    t_ns = time.time_ns()
                    publish([feed.log(t_ns, level_of(line), line, name) for name, line in tail.poll()])

            next_logs = 0.0
            while not stop.is_set() and time.monotonic() < end:
                now = time.monotonic()
                drain(logs=now >= next_logs)
                if now >= next_logs:
                    next_logs = now + LOGS_S
                if cfg.layout is not None and len(feed.schemas) != schemas_seen:
                    schemas_seen = len(feed.schemas)
                    wanted = session_layout(feed)
                    if wanted != layout_written:  # at start, then once each station's schema is known
                        _write_atomic(cfg.layout, json.dumps(wanted, indent=2, ensure_ascii=False) + "\n")
                        layout_written = wanted
                stop.event.wait(DRAIN_S)
            drain(logs=True)  # what came since the last pass: the stations' closing lines, when run stops them first
            for entity in (*subs.values(), alive, token):
                entity.undeclare()
    finally:
        server.stop()
    wall = time.monotonic() - started
    summary = {**feed.summary(), "port": port, "wall_s": wall, "cpu_s": own_cpu_seconds(), "channels": len(publish.channels)}
    if cfg.summary_json is not None:
        _write_atomic(cfg.summary_json, strict_json.dumps(summary, indent=1))
    sent = sum(feed.sent.values())
    missed = sum(feed.batches_missed.values())
    say(
        f"view: sent {sent} messages on {len(publish.channels)} channels in {wall:.1f} s ({sent / max(wall, 1e-9):.0f}/s); "
        f"{missed} batches missed (ring full)" + (f", {sum(feed.undecodable.values())} undecodable" if feed.undecodable else "")
    )
    return 0


def main(args: argparse.Namespace) -> int:
    zconf = zenoh_config(args)
    cfg = ViewConfig(
        session=args.session,
        host=args.host,
        port=args.port,
        rate_hz=args.rate_hz,
        layout=args.layout,
        logs=args.logs,
        duration_s=args.duration,
        summary_json=args.summary_json,
        quiet=args.quiet,
    )
    if cfg.logs is not None and not cfg.logs.is_dir():
        log.warning(f"{cfg.logs} is not a folder (yet); following it once it is")
    return run(cfg, zconf)
