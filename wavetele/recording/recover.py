"""``wavetele recover BROKEN.mcap -o FIXED.mcap``: rebuild a valid, indexed file from an unfinished one.

The command's description (its ``--help``) and flags: ``recover_args``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from wavetele import __version__
from wavetele.common.config import ConfigError
from wavetele.recording.layout import suffix_of
from wavetele.recording.mcap_file import SalvageReport, salvage

__all__ = ["RecoverResult", "recover"]


@dataclass
class RecoverResult:
    source: SalvageReport
    messages: int = 0
    per_topic: Counter = field(default_factory=Counter)
    metadata: int = 0
    attachments: int = 0

    def line(self, src: Path, dst: Path) -> str:
        s = self.source
        per = ", ".join(f"{suffix_of(t)} {n}" for t, n in sorted(self.per_topic.items()))
        if s.finished:
            state = "it was complete"
        elif s.good_bytes == s.size_bytes:
            state = f"unfinished (no summary or footer), all {s.size_bytes} bytes readable"
        else:
            state = f"unfinished, read {s.good_bytes} of {s.size_bytes} bytes; the rest is a partial record ({s.stopped_by})"
        return (
            f"recover: {src}: {state}; recovered {self.messages} messages on {len(self.per_topic)} channels "
            f"({per or 'none'}), {self.metadata} metadata, {self.attachments} attachments → {dst}"
        )


def recover(src: str | Path, dst: str | Path, *, chunk_size: int = 1024 * 1024) -> RecoverResult:
    """Copy every readable record of ``src`` into a finished ``dst``; returns what was kept."""
    src, dst = Path(src), Path(dst)
    if dst.exists() and src.resolve() == dst.resolve():
        raise ConfigError("-o", str(dst), "must differ from the broken file (it is kept as it is)")
    result = RecoverResult(SalvageReport())
    records = salvage(src, result.source)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with dst.open("wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        topics: dict[int, str] = {}
        started = False
        for r in records:
            if isinstance(r, Header):
                writer.start(profile=r.profile, library=f"{r.library} (recovered by wavetele/{__version__})")
                started = True
                continue
            if not started:
                writer.start(library=f"wavetele/{__version__} recover")
                started = True
            if isinstance(r, Message):
                cid = channels.get(r.channel_id)
                if cid is None:
                    continue  # a message before its channel: not valid MCAP, nothing to attach it to
                writer.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
                result.messages += 1
                result.per_topic[topics[r.channel_id]] += 1
            elif isinstance(r, Channel) and r.id not in channels:
                channels[r.id] = writer.register_channel(r.topic, r.message_encoding, schemas.get(r.schema_id, 0), r.metadata)
                topics[r.id] = r.topic
            elif isinstance(r, Schema) and r.id not in schemas:
                schemas[r.id] = writer.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Metadata):
                writer.add_metadata(r.name, r.metadata)
                result.metadata += 1
            elif isinstance(r, Attachment):
                writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
                result.attachments += 1
        if not started:
            writer.start(library=f"wavetele/{__version__} recover")
        s = result.source
        writer.add_metadata(
            "recovery",
            {
                "source": str(src),
                "source_bytes": str(s.size_bytes),
                "good_bytes": str(s.good_bytes),
                "source_finished": str(s.finished).lower(),
                "stopped_by": s.stopped_by,
                "messages": str(result.messages),
                "recovered_ns": str(time.time_ns()),
            },
        )
        writer.finish()
    return result


def main(args: argparse.Namespace) -> int:
    out = args.out or args.file.with_name(args.file.stem + "-fixed.mcap")
    result = recover(args.file, out)
    print(result.line(args.file, out))
    return 0
