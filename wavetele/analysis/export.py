"""``wavetele export FILE --foxglove -o OUT.mcap``: the recording as JSON channels Foxglove can plot.

The command's description (its ``--help``) and flags: ``export_args``.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.well_known import MessageEncoding

from wavetele.analysis.foxglove import json_value, schema_for
from wavetele.common.config import ConfigError
from wavetele.common.packets import WavePacket
from wavetele.kit.progress import Progress
from wavetele.recording.layout import ChannelSpec, McapSink, kind_of
from wavetele.recording.mcap_file import RecordingError
from wavetele.recording.reader import Recording

__all__ = ["ExportResult", "export_foxglove"]


@dataclass
class ExportResult:
    written: Counter = field(default_factory=Counter)  # per output topic
    skipped: Counter = field(default_factory=Counter)  # per input topic: payloads not of their kind


def _spec(topic: str, first: bytes) -> ChannelSpec:
    kind = kind_of(topic.lstrip("/"))
    schema = schema_for(kind, json.loads(first), topic.rsplit("/", 1)[-1])
    return ChannelSpec(MessageEncoding.JSON, schema["title"], schema)


def export_foxglove(
    src: str | Path,
    dst: str | Path,
    *,
    keys: list[str] | None = None,
    exclude: list[str] | None = None,
    progress: Progress | None = None,
) -> ExportResult:
    """Write ``dst``: every selected message of ``src`` as JSON with its schema (see the module docstring)."""
    rec = Recording(src)
    dst = Path(dst)
    if dst.exists() and dst.resolve() == rec.path.resolve():
        raise ConfigError("-o", str(dst), "must differ from the input file")
    result = ExportResult()
    sink = McapSink.create(dst, spec=_spec)
    total = max(1, rec.message_count)
    for i, m in enumerate(rec.messages(keys, exclude=exclude or ())):
        if (m.kind == "wave" and not isinstance(m.value, WavePacket)) or isinstance(m.value, bytes):
            result.skipped[m.topic] += 1
            continue
        data = json.dumps(json_value(m.kind, m.value), separators=(",", ":"), allow_nan=False).encode()
        sink.write("/" + m.topic, m.log_ns, data, m.publish_ns, m.sequence)
        if progress is not None and not i % 5000:
            progress(i / total)
    for name, values in rec.metadata.items():
        sink.metadata(name, values)
    for name, data in rec.attachments.items():
        sink.attachment(name, "application/toml" if name.endswith(".toml") else "application/octet-stream", data, rec.start_ns)
    result.written.update(sink.counts)
    sink.finish()
    return result


def main(args: argparse.Namespace) -> int:
    if not args.foxglove:
        raise ConfigError("export", "", "choose an output format: --foxglove")
    out = args.out or args.file.with_name(args.file.stem + "-foxglove.mcap")
    progress = Progress(f"export {args.file.name}", enabled=not args.quiet)
    try:
        result = export_foxglove(args.file, out, keys=args.keys, exclude=args.exclude, progress=progress)
    except RecordingError:
        out.unlink(missing_ok=True)
        raise
    progress.done()
    skipped = f"; left out {sum(result.skipped.values())} invalid payloads ({dict(result.skipped)})" if result.skipped else ""
    print(f"export: wrote {sum(result.written.values())} JSON messages on {len(result.written)} channels to {out}{skipped}")
    return 0
