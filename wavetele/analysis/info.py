"""``wavetele info FILE``: what a recording holds, like ``mcap info``.

The command's description (its ``--help``) and flags: ``info_args``.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import msgpack
import numpy as np

from wavetele.recording.reader import Recording

__all__ = ["ChannelStats", "SeqStats", "describe", "format_info", "seq_stats"]


@dataclass
class SeqStats:
    """Sequence numbers of one wave key, per sender incarnation."""

    incarnations: int = 0
    expected: int = 0  # Σ (max − min + 1)
    unique: int = 0
    missing: int = 0  # gaps: numbers between the first and last never seen
    duplicates: int = 0
    reordered: int = 0  # arrived after a higher number
    longest_gap: int = 0


def seq_stats(pairs: list[tuple[int, int]]) -> SeqStats:
    """``pairs`` = (incarnation, seq) in arrival order."""
    out = SeqStats()
    by_inc: dict[int, list[int]] = {}
    for inc, seq in pairs:
        by_inc.setdefault(inc, []).append(seq)
    for seqs in by_inc.values():
        a = np.array(seqs, dtype=np.int64)
        u = np.unique(a)
        out.incarnations += 1
        out.expected += int(u[-1] - u[0] + 1)
        out.unique += len(u)
        out.duplicates += len(a) - len(u)
        out.reordered += int(np.sum(a[1:] < np.maximum.accumulate(a)[:-1])) if len(a) > 1 else 0
        if len(u) > 1:
            out.longest_gap = max(out.longest_gap, int(np.max(np.diff(u)) - 1))
    out.missing = out.expected - out.unique
    return out


@dataclass
class ChannelStats:
    topic: str
    encoding: str
    count: int
    first_ns: int = 0
    last_ns: int = 0
    rate_hz: float = 0.0
    bytes: int = 0
    seq: SeqStats | None = None
    undecodable: int = 0


def describe(path: str | Path) -> dict:
    """Everything ``wavetele info`` prints, as plain data."""
    rec = Recording(path)
    chans = {t: ChannelStats(t, c.encoding, c.count) for t, c in sorted(rec.channels.items())}
    wave_pairs: dict[str, list[tuple[int, int]]] = {t: [] for t, c in rec.channels.items() if c.kind == "wave"}
    for m in rec.raw():
        c = chans[m.topic]
        if not c.first_ns:
            c.first_ns = m.log_ns
        c.last_ns = m.log_ns
        c.bytes += len(m.data)
        pairs = wave_pairs.get(m.topic)
        if pairs is not None:
            try:
                d = msgpack.unpackb(m.data)
                pairs.append((int(d["inc"]), int(d["seq"])))
            except Exception:  # counted: a wave key carrying something that is not a packet
                c.undecodable += 1
    for t, c in chans.items():
        span = (c.last_ns - c.first_ns) / 1e9
        c.rate_hz = (c.count - 1) / span if c.count > 1 and span > 0 else 0.0
        if t in wave_pairs:
            c.seq = seq_stats(wave_pairs[t])
    return {
        "file": str(rec.path),
        "size_bytes": os.path.getsize(rec.path),
        "session": rec.session,
        "messages": rec.message_count,
        "chunks": rec.chunk_count,
        "start_ns": rec.start_ns,
        "end_ns": rec.end_ns,
        "duration_s": rec.duration_s,
        "channels": [asdict(c) for c in chans.values()],
        "metadata": rec.metadata,
        "attachments": {name: len(data) for name, data in rec.attachments.items()},
    }


def _time(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def format_info(d: dict) -> str:
    lines = [
        f"file:        {d['file']} ({d['size_bytes'] / 1e6:.2f} MB)",
        f"session:     {d['session'] or '(none)'}",
        f"messages:    {d['messages']} in {d['chunks']} chunks",
        f"duration:    {d['duration_s']:.3f} s",
        f"start, end:  {_time(d['start_ns'])}, {_time(d['end_ns'])}" if d["messages"] else "start, end:  (no messages)",
        "channels:",
    ]
    width = max((len(c["topic"]) for c in d["channels"]), default=10)
    for c in d["channels"]:
        span = (c["last_ns"] - c["first_ns"]) / 1e9
        line = f"  {c['topic']:<{width}}  {c['count']:>8} msgs  {c['rate_hz']:>8.1f} Hz  {span:>8.2f} s  {c['encoding']}"
        s = c["seq"]
        if s is not None:
            line += (
                f"  seq: {s['missing']} missing (longest gap {s['longest_gap']}), {s['duplicates']} duplicates, "
                f"{s['reordered']} reordered, {s['incarnations']} incarnation(s)"
            )
        if c["undecodable"]:
            line += f"  {c['undecodable']} undecodable"
        lines.append(line)
    lines.append("metadata:" + ("" if d["metadata"] else " none"))
    for name, values in d["metadata"].items():
        keys = ", ".join(f"{k}={v if len(v) < 40 else v[:37] + '...'}" for k, v in values.items())
        lines.append(f"  {name}: {keys}")
    lines.append("attachments:" + ("" if d["attachments"] else " none"))
    lines.extend(f"  {name}: {size} bytes" for name, size in d["attachments"].items())
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    d = describe(args.file)
    print(json.dumps(d, indent=1) if args.json else format_info(d))
    return 0
