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

from wavetele.analysis.foxglove import LOG_SCHEMA, json_value, log_from_payload, log_record, schema_for
from wavetele.analysis.foxglove_layout import layout
from wavetele.analysis.foxglove_rules import foxglove_schema_errors
from wavetele.common.config import ConfigError
from wavetele.common.keys import session_of, suffix_of
from wavetele.common.packets import WavePacket
from wavetele.kit.progress import Progress
from wavetele.recording.layout import ChannelSpec, McapSink, kind_of
from wavetele.recording.mcap_file import RecordingError
from wavetele.recording.reader import Recording

__all__ = ["ExportResult", "export_foxglove", "layout_for"]


@dataclass
class ExportResult:
    written: Counter = field(default_factory=Counter)  # per output topic
    skipped: Counter = field(default_factory=Counter)  # per input topic: payloads not of their kind
    schemas: dict[str, dict] = field(default_factory=dict)  # output topic → its JSON schema


def _schema_name(kind: str, topic: str) -> str:
    """What makes a schema title unique: the role of state and meta, the key below the session otherwise."""
    rest = suffix_of(topic.lstrip("/"))
    return rest.split("/", 1)[-1] if kind in ("state", "meta") else rest if kind == "other" else ""


def _log_topic(topic: str) -> str:
    """Where the log records and an alive channel's changes go as ``foxglove.Log``: ``/wavetele/<session>/log``, the one log topic of a
    session (a Log panel renders one topic, as ROS's ``/rosout``; the live view sends the processes' lines there too)."""
    session = session_of(topic)
    return f"/wavetele/{session}/log" if session else "/log"


class _Specs:
    """The channel spec of each exported topic, refusing a schema Foxglove's parser would reject."""

    def __init__(self, result: ExportResult):
        self.result = result
        self.log_topics: set[str] = set()

    def __call__(self, topic: str, first: bytes) -> ChannelSpec:
        if topic in self.log_topics:
            schema = LOG_SCHEMA
        else:
            kind = kind_of(topic.lstrip("/"))
            schema = schema_for(kind, json.loads(first), _schema_name(kind, topic))
        errors = foxglove_schema_errors(schema, schema["title"])
        if errors:  # the schemas are built to the rules: this is a bug here, not a bad input
            raise AssertionError(f"{topic}: schema Foxglove would reject: {'; '.join(errors)}")
        self.result.schemas[topic] = schema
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
    specs = _Specs(result)
    sink = McapSink.create(dst, spec=specs)
    total = max(1, rec.message_count)
    for i, m in enumerate(rec.messages(keys, exclude=exclude or ())):
        if (m.kind == "wave" and not isinstance(m.value, WavePacket)) or isinstance(m.value, bytes):
            result.skipped[m.topic] += 1
            continue
        if m.kind == "log":  # a process's logging record: on the one log topic only, as foxglove.Log
            record = log_from_payload(m.value, m.log_ns)
            if record is None:
                result.skipped[m.topic] += 1
                continue
            log_topic = _log_topic(m.topic)
            specs.log_topics.add(log_topic)
            t_ns = record["timestamp"]["sec"] * 1_000_000_000 + record["timestamp"]["nsec"]
            sink.write(log_topic, t_ns, json.dumps(record, separators=(",", ":")).encode(), t_ns)
            continue
        data = json.dumps(json_value(m.kind, m.value), separators=(",", ":"), allow_nan=False).encode()
        sink.write("/" + m.topic, m.log_ns, data, m.publish_ns, m.sequence)
        if m.kind == "alive" and isinstance(m.value, dict):
            role = m.topic.rsplit("/", 1)[-1]
            text = f"{role} is {'alive' if m.value.get('alive') else 'gone'} (liveliness)"
            log_topic = _log_topic(m.topic)
            specs.log_topics.add(log_topic)
            sink.write(log_topic, m.log_ns, json.dumps(log_record(m.log_ns, "info", text, role)).encode(), m.log_ns)
        if progress is not None and not i % 5000:
            progress(i / total)
    for name, values in rec.metadata.items():
        sink.metadata(name, values)
    for name, data in rec.attachments.items():
        sink.attachment(name, "application/toml" if name.endswith(".toml") else "application/octet-stream", data, rec.start_ns)
    result.written.update(sink.counts)
    sink.finish()
    return result


def layout_for(result: ExportResult) -> dict:
    """The Foxglove layout of an exported recording (its first session with station state)."""
    states = {t: s for t, s in result.schemas.items() if kind_of(t.lstrip("/")) == "state"}
    sessions = [session_of(t) for t in states] or [session_of(t) for t in result.schemas]
    session = next((s for s in sessions if s), "")
    props = {t.rsplit("/", 1)[-1]: s["properties"] for t, s in states.items() if session_of(t) == session}
    return layout(session, props)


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
    if args.layout:
        args.layout.write_text(json.dumps(layout_for(result), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    skipped = f"; left out {sum(result.skipped.values())} invalid payloads ({dict(result.skipped)})" if result.skipped else ""
    print(f"export: wrote {sum(result.written.values())} JSON messages on {len(result.written)} channels to {out}{skipped}")
    return 0
