"""``wavetele record``: write a session to MCAP, from a process of its own.

What it subscribes to (``SessionKeys.recorded``): the stations' and netem's batches
(``state/<role>``, ``netem/truth``: every telemetry row, every wave packet as sent, every
packet's fate, once each), ``meta/<role>``, netem's state and the processes' log records (``log/<role>``); not the real-time wave keys, whose
packets are already in the batches (``--all-keys`` records those too, e.g. for a foreign stack);
``--include`` / ``--exclude`` choose other keys (``wavetele.recording.key_filter``).

The command's description (its ``--help``) and flags: ``recorder_args``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import shutil
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import msgpack
import zenoh

from wavetele import __version__
from wavetele.common.config import ConfigError
from wavetele.common.keys import SessionKeys
from wavetele.kit.logs import STDOUT, publish_logs
from wavetele.kit.realtime import make_realtime
from wavetele.kit.record_barrier import FINAL
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import declare_data_publisher, open_session, zenoh_config
from wavetele.recording.allocator import heap_stats, limit_arenas, map_large, trimmer
from wavetele.recording.key_filter import KeyFilter, session_key_expr
from wavetele.recording.layout import McapSink, alive_payload, kind_of, stamp, suffix_of
from wavetele.recording.recorder_args import CHUNK_KIB, FLUSH_S, MIN_FREE_MIB, QUEUE_MIB
from wavetele.recording.sample_ring import SampleRing

log = logging.getLogger(__name__)  # through wavetele.kit.logs: queued, written by its own thread

__all__ = ["RecordConfig", "Recorder", "key_filter", "open_output", "run"]

_VOLATILE_META = ("tick", "t_ns", FINAL)  # change every second, or only at the end: no reason for new metadata
# the writer's nap when the queue is empty; at 0.5 ms its wake-ups and GIL hand-overs cost the
# recorder 7 µs of CPU per message at 8 000 msg/s (0.24 context switches per message; 0.04 at 5 ms)
_IDLE_S = 0.005
# each link's socket receive buffer (the kernel doubles it: 8 MiB), where samples wait while the recorder has no CPU.
# Autotuned it stayed at 0.13–0.4 MiB; a recorder stopped 8 s mid-run then lost 460 of netem's truth records a
# direction, because the senders' Zenoh queues (DROP) filled behind it. With this it lost none.
_RCVBUF = 4 << 20


@dataclass(frozen=True)
class RecordConfig:
    out: Path  # the MCAP file to write
    session: str  # record wavetele/<session>/**
    queue_mib: float = QUEUE_MIB  # the ring between the Zenoh callbacks and the writer: ~24 s of a 1 kHz run (8 000 msg/s)
    flush_s: float = FLUSH_S  # how often finished chunks reach the disk: what survives a SIGKILL
    # uncompressed size that closes a chunk before the flush does; each chunk's index stays in memory
    # until the file's summary (≈ 0.2 KiB serialised): at 256 KiB a 1 kHz run made 7 a second
    chunk_kib: int = CHUNK_KIB
    min_free_mib: float = MIN_FREE_MIB  # refuse to start with less free disk than this
    overwrite: bool = False  # replace an existing file
    duration_s: float | None = None  # stop by itself after this long (None: until a signal)
    quiet: bool = False
    all_keys: bool = False  # every key of the session, the real-time wave keys included (default: the recorded ones)
    rt_priority: int = 0  # SCHED_FIFO for every thread of the recorder (0: normal scheduling): CPU hogs cannot starve it
    include: tuple[str, ...] = ()  # key expressions to subscribe to instead of the default set (--include)
    exclude: tuple[str, ...] = ()  # and keys not to store, even where an include covers them (--exclude)

    def __post_init__(self) -> None:
        if not self.queue_mib >= 0.01:
            raise ConfigError("--queue-mib", str(self.queue_mib), "must be at least 0.01")
        if self.flush_s <= 0:
            raise ConfigError("--flush-s", str(self.flush_s), "must be positive")
        if self.chunk_kib < 1:
            raise ConfigError("--chunk-kib", str(self.chunk_kib), "must be at least 1")


def open_output(cfg: RecordConfig) -> McapSink:
    """Create the file and write its header now, so an unwritable path or a full disk fails before anything is subscribed."""
    path = cfg.out
    if path.is_file() and not cfg.overwrite:
        raise ConfigError("--out", str(path), "already exists (use --overwrite to replace it)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", str(path), f"cannot create its folder: {exc.strerror or exc}") from None
    free_mib = shutil.disk_usage(path.parent).free / 2**20
    if free_mib < cfg.min_free_mib:
        raise ConfigError(
            "--out", str(path), f"only {free_mib:.0f} MiB free on its disk, need {cfg.min_free_mib:.0f} (--min-free-mib)"
        )
    try:
        f = path.open("wb")
    except OSError as exc:
        raise ConfigError("--out", str(path), f"cannot write: {exc.strerror or exc}") from None
    try:
        sink = McapSink(f, chunk_size=cfg.chunk_kib * 1024)
        sink.flush()
        if path.is_file():
            os.fsync(f.fileno())
    except OSError as exc:
        with contextlib.suppress(OSError):  # closing flushes the same unwritable buffer again
            f.close()
        raise ConfigError("--out", str(path), f"cannot write: {exc.strerror or exc}") from None
    return sink


@dataclass
class Recorder:
    """The queue between Zenoh callbacks and the writer thread, and what the writer does with each sample."""

    cfg: RecordConfig
    sink: McapSink
    queue: SampleRing = field(init=False)
    keys: KeyFilter = field(init=False)  # what is subscribed and which samples are stored
    # samples taken in; each counter has one writer, because the sample and liveliness callbacks
    # may run on different threads and ``+= 1`` from two threads can lose an increment
    samples: int = 0
    alive_changes: int = 0
    dropped: int = 0
    high_water: int = 0
    flushes: int = 0
    error: str | None = None
    started_ns: int = field(default_factory=time.time_ns)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stopping: threading.Event = field(default_factory=threading.Event)
    _kinds: dict[str, str] = field(default_factory=dict)
    _meta_written: dict[str, dict] = field(default_factory=dict)
    _meta_latest: dict[str, dict] = field(default_factory=dict)
    _attachments: dict[str, bytes] = field(default_factory=dict)
    _thread: threading.Thread | None = None
    finals: set[str] = field(default_factory=set)  # nonces of the publishers' final meta records (record_barrier)

    def __post_init__(self) -> None:
        self.queue = SampleRing(round(self.cfg.queue_mib * 2**20))
        self.keys = key_filter(self.cfg)

    # --- Zenoh side: timestamp, enqueue, never block ---------------------------------------
    def _enqueue(self, topic: str, recv_ns: int, data: bytes) -> None:
        q = self.queue
        if not q.put(topic, recv_ns, data):
            with self._lock:
                self.dropped += 1
            return
        n = len(q)
        if n > self.high_water:
            self.high_water = n

    @property
    def received(self) -> int:
        return self.samples + self.alive_changes

    def on_sample(self, sample: zenoh.Sample, via: int = 0) -> None:
        """A sample from subscription ``via``: stored if that subscription owns its key (``KeyFilter``)."""
        recv_ns = time.time_ns()
        if sample.kind == zenoh.SampleKind.PUT:
            topic = str(sample.key_expr)
            stored, meta = self.keys.owner(topic) == via, "/meta/" in topic
            if not (stored or meta):
                return
            data = sample.payload.to_bytes()
            if stored:
                self.samples += 1
                self._enqueue(topic, recv_ns, data)
            if meta:  # once a second per process: cheap enough to read here; a final counts even if not stored
                self._note_final(data)

    def _note_final(self, data: bytes) -> None:
        """A publisher's last meta record: from now on the status confirms it has everything before it."""
        try:
            nonce = msgpack.unpackb(data, raw=False).get(FINAL)
        except Exception:  # malformed meta is recorded as it is; it confirms nothing
            return
        if isinstance(nonce, str):
            self.finals.add(nonce)

    def on_alive(self, sample: zenoh.Sample) -> None:
        if not self.keys.keeps_alive(str(sample.key_expr)):
            return
        self.alive_changes += 1
        self._enqueue(str(sample.key_expr), time.time_ns(), alive_payload(sample.kind == zenoh.SampleKind.PUT))

    def status(self) -> dict:
        return {
            "out": str(self.cfg.out),
            "received": self.received,
            "written": sum(self.sink.counts.values()),
            "dropped": self.dropped,
            "queued": len(self.queue),
            "queued_mib": self.queue.used / 2**20,
            "high_water": self.high_water,
            "flushes": self.flushes,
            "error": self.error,
            "per_key": dict(self.sink.counts),
            "finals": sorted(self.finals),
            "memory": {"python_blocks": sys.getallocatedblocks(), "c_heap": heap_stats()},
        }

    def on_status(self, query: zenoh.Query) -> None:
        query.reply(query.key_expr, json.dumps(self.status()).encode())

    # --- writer thread ---------------------------------------------------------------------
    def start(self) -> Recorder:
        self._thread = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._thread.start()
        return self

    def _write_loop(self) -> None:
        try:
            self._drain()
        except OSError as exc:  # disk full, device gone: stop recording, keep what was flushed
            self.error = f"writing {self.cfg.out} failed: {exc.strerror or exc}"

    def _drain(self) -> None:
        q, sink, write, trim = self.queue, self.sink, self.write, trimmer()
        next_flush = time.monotonic() + self.cfg.flush_s
        while True:
            item = q.get()
            if item is None:
                if self._stopping.is_set():
                    return
                time.sleep(_IDLE_S)
            else:
                write(*item)
            now = time.monotonic()
            if now >= next_flush:
                sink.flush()
                if trim is not None:
                    trim()
                self.flushes += 1
                next_flush = now + self.cfg.flush_s

    def write(self, topic: str, recv_ns: int, data: bytes) -> None:
        """One sample into the file (writer thread only): stamps from the payload, metadata from meta."""
        kind = self._kinds.get(topic)
        if kind is None:
            kind = self._kinds[topic] = kind_of(topic)
            log.debug("new channel %s (%s)", topic, kind)  # once per key: -v shows what the file will hold as it comes
        publish_ns, seq = stamp(kind, data, recv_ns)
        self.sink.write(topic, recv_ns, data, publish_ns, seq)
        if kind == "meta":
            self._meta(topic, data, recv_ns)

    def _meta(self, topic: str, data: bytes, recv_ns: int) -> None:
        try:
            d = msgpack.unpackb(data, raw=False)
        except Exception:  # a malformed meta message is recorded, just not turned into metadata
            return
        if not isinstance(d, dict):
            return
        name = suffix_of(topic)
        self._meta_latest[name] = d
        text = d.get("scenario_toml")
        if isinstance(text, str) and d.get("role") == "master" and "scenario.toml" not in self._attachments:
            self._attach("scenario.toml", text.encode(), recv_ns)
        if name not in self._meta_written:
            self._meta_written[name] = d
            self.sink.metadata(name, _strings(d))

    def _attach(self, name: str, data: bytes, log_ns: int) -> None:
        self._attachments[name] = data
        self.sink.attachment(name, "application/toml", data, log_ns)

    def _attach_other_scenarios(self) -> None:
        """Another process's scenario, at the end, when it differs from the master's (or there was no master)."""
        for name, d in self._meta_latest.items():
            text = d.get("scenario_toml")
            if isinstance(text, str) and d.get("role") != "master" and text.encode() not in self._attachments.values():
                role = str(d.get("role", name.rsplit("/", 1)[-1]))
                self._attach("scenario.toml" if not self._attachments else f"scenario-{role}.toml", text.encode(), time.time_ns())

    def finish(self, stopped_by: str) -> None:
        """Drain the queue, write the closing metadata, summary and index."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join()
        if self.error is not None:
            return
        try:
            self._attach_other_scenarios()
            offsets = {}
            for name, d in self._meta_latest.items():
                if _lasting(d) != _lasting(self._meta_written.get(name, {})):
                    self.sink.metadata(name, _strings(d))
                if d.get("clock_offset_ns") is not None:
                    offsets[name.rsplit("/", 1)[-1]] = d["clock_offset_ns"]
            self.sink.metadata(
                "recording",
                {
                    "session": self.cfg.session,
                    "recorder_host": socket.gethostname(),
                    "recorder_pid": str(os.getpid()),
                    "recorder_version": __version__,
                    "started_ns": str(self.started_ns),
                    "stopped_ns": str(time.time_ns()),
                    "stopped_by": stopped_by,
                    "received": str(self.received),
                    "dropped_queue_full": str(self.dropped),
                    "queue_mib": str(self.cfg.queue_mib),
                    "queue_high_water": str(self.high_water),
                    "flushes": str(self.flushes),
                    "clock_offsets_ns": json.dumps(offsets),
                    "subscribed": json.dumps(self.keys.subscriptions),
                    "excluded": json.dumps(self.keys.exclude),
                },
            )
            self.sink.finish()
        except OSError as exc:
            self.error = f"finishing {self.cfg.out} failed: {exc.strerror or exc}"

    def summary_line(self) -> str:
        counts = self.sink.counts
        per = ", ".join(f"{suffix_of(t)} {n}" for t, n in sorted(counts.items()))
        return (
            f"record: {self.cfg.out}: {sum(counts.values())} messages on {len(counts)} channels ({per or 'none'}); "
            f"dropped {self.dropped} (queue full), queue high water {self.high_water} samples (ring {self.cfg.queue_mib:g} MiB)"
        )


def _lasting(meta: dict) -> dict:
    """A meta map without the fields that change every second (a change of the rest is worth a new metadata record)."""
    return {k: v for k, v in meta.items() if k not in _VOLATILE_META}


def _strings(d: dict) -> dict[str, str]:
    """A meta map as MCAP metadata (string → string); the scenario text is the attachment instead."""
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in d.items() if k != "scenario_toml"}


def key_filter(cfg: RecordConfig) -> KeyFilter:
    """The subscriptions: ``--include`` if given, else every key (``--all-keys``) or the default set."""
    keys = SessionKeys(cfg.session)
    subs = cfg.include or ((keys.all,) if cfg.all_keys else keys.recorded)
    return KeyFilter(subs, cfg.exclude, explicit=bool(cfg.include))


def run(cfg: RecordConfig, zconf: zenoh.Config) -> int:
    """Record until a signal (or ``duration_s``); returns the exit code. The file is finished on every way out."""
    limit_arenas(2)  # before the writer and Zenoh start their threads
    # below the loops and netem, above everything of normal priority: the recording path must keep up (refused: normal)
    rt = make_realtime(cfg.rt_priority)
    map_large(128 << 10)
    sink = open_output(cfg)
    keys = SessionKeys(cfg.session)
    rec = Recorder(cfg, sink).start()
    stopped_by = "error"
    try:
        with (
            GracefulStop("record") as stop,
            open_session(zconf) as zs,
            publish_logs(zs, keys.log("record"), "record"),  # its own records too, heard on log/* like the others'
        ):
            wanted = rec.keys.subscriptions
            subs = [zs.declare_subscriber(k, partial(rec.on_sample, via=i)) for i, k in enumerate(wanted)]
            if not rec.keys.covers(keys.meta("*")):  # the final meta records still confirm (record_barrier), unstored
                subs.append(zs.declare_subscriber(keys.meta("*"), partial(rec.on_sample, via=len(wanted))))
            alive = zs.liveliness().declare_subscriber(keys.alive_all, rec.on_alive, history=True)
            status = zs.declare_queryable(keys.record_status, rec.on_status)
            token = zs.liveliness().declare_token(keys.alive("record"))
            meta_pub = declare_data_publisher(zs, keys.meta("record"))
            meta = {
                "role": "record",
                "session": cfg.session,
                "host": socket.gethostname(),
                "pid": os.getpid(),
                "version": __version__,
                "start_ns": rec.started_ns,
                "out": str(cfg.out),
            }
            log.info(
                f"record: recording {', '.join(wanted)}"
                + (f" except {', '.join(cfg.exclude)}" if cfg.exclude else "")
                + f" to {cfg.out}"
                + (f" (SCHED_FIFO {cfg.rt_priority})" if cfg.rt_priority and not rt else ""),
                extra=STDOUT,  # the start and summary lines always went to stdout
            )
            end = math.inf if cfg.duration_s is None else time.monotonic() + cfg.duration_s
            while not stop.is_set() and rec.error is None and time.monotonic() < end:
                meta_pub.put(msgpack.packb({**meta, "t_ns": time.time_ns()}))
                stop.event.wait(max(0.0, min(1.0, end - time.monotonic())))
            for entity in (*subs, alive, status, token, meta_pub):
                entity.undeclare()
            stopped_by = stop.signal_name or ("error" if rec.error else "duration")
    finally:
        rec.finish(stopped_by)
    if rec.error is not None:
        log.error(
            f"{rec.error}; the file holds everything up to the last flush — recover it with: "
            f"wavetele recover {cfg.out} -o FIXED.mcap"
        )
        return 1
    log.info(rec.summary_line(), extra=STDOUT)
    return 0


def main(args: argparse.Namespace) -> int:
    args.cfg = [f"transport/link/tcp/so_rcvbuf:{_RCVBUF}", *args.cfg]  # a later --cfg of the user's wins
    zconf = zenoh_config(args)
    out = args.out or Path("recordings") / f"{args.session}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration", str(args.duration), "must be positive")
    cfg = RecordConfig(
        out=out,
        session=args.session,
        queue_mib=args.queue_mib,
        flush_s=args.flush_s,
        chunk_kib=args.chunk_kib,
        min_free_mib=args.min_free_mib,
        overwrite=args.overwrite,
        duration_s=args.duration,
        quiet=args.quiet,
        all_keys=args.all_keys,
        rt_priority=args.rt_priority,
        include=tuple(session_key_expr(k, args.session, "--include") for k in args.include),
        exclude=tuple(session_key_expr(k, args.session, "--exclude") for k in args.exclude),
    )
    return run(cfg, zconf)
