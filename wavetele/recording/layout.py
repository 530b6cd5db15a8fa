"""How a Zenoh sample becomes an MCAP message, shared by the recorder, recovery, export and tests.

One channel per key expression (topic = the key, registered when first seen); payload bytes
exactly as received; ``log_time`` = receive time; ``publish_time`` = the sender's own stamp
when the payload carries one, else the receive time; ``sequence`` = the payload's sequence
number mod 2³² (wave packet ``seq``), else 0. Batches are stored as they came, without
unpacking them; the reader expands them (``wavetele.recording.expand``).

| kind | keys under ``wavetele/<session>/`` | encoding | publish time | sequence |
|---|---|---|---|---|
| state | ``state/<role>`` (a batch: telemetry rows and the wave packets sent) | msgpack | receive time | — |
| truth | ``netem/truth`` (a batch of truth rows) | msgpack | receive time | — |
| meta | ``meta/<role>`` | msgpack | ``t_ns`` if present | — |
| log | ``log/<role>`` (a ``logging`` record: ``wavetele.kit.logs``) | msgpack | ``t_ns`` | — |
| netem-state, other | anything else | msgpack (json / octet-stream if not) | ``t_ns`` if present | — |
| alive | ``alive/<role>`` (liveliness changes) | json ``{"alive": bool}`` | — | — |
| wave | ``m2s/sent`` ``m2s/recv`` ``s2m/sent`` ``s2m/recv``: not recorded by default (each packet is in its sender's batch, its fate in netem's truth); ``wavetele record --all-keys`` records them | msgpack | ``t`` | ``seq`` |
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import msgpack
from mcap.well_known import MessageEncoding, SchemaEncoding

from wavetele import __version__
from wavetele.common.keys import session_of, suffix_of
from wavetele.recording.writer import ChunkedWriter

__all__ = [
    "ALIVE_SCHEMA",
    "KINDS",
    "WAVE_SUFFIXES",
    "ChannelSpec",
    "McapSink",
    "alive_payload",
    "kind_of",
    "msgpack_spec",
    "session_of",
    "stamp",
    "suffix_of",
]

LIBRARY = f"wavetele/{__version__}"
WAVE_SUFFIXES = ("m2s/sent", "m2s/recv", "s2m/sent", "s2m/recv")
KINDS = ("wave", "state", "truth", "meta", "netem-state", "alive", "log", "other")
_U32 = 1 << 32
_U64 = 1 << 64
ALIVE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "wavetele.Alive",
    "description": "A liveliness token appeared (alive) or disappeared (not alive).",
    "type": "object",
    "properties": {"alive": {"type": "boolean"}},
    "required": ["alive"],
}


def kind_of(topic: str) -> str:
    """Which of :data:`KINDS` a key expression carries."""
    rest = suffix_of(topic)
    if rest in WAVE_SUFFIXES:
        return "wave"
    head = rest.split("/", 1)[0]
    if head in ("state", "meta", "alive", "log"):
        return head
    if rest == "netem/truth":
        return "truth"
    if rest == "netem/state":
        return "netem-state"
    return "other"


def alive_payload(alive: bool) -> bytes:
    return b'{"alive":true}' if alive else b'{"alive":false}'


def _u64(v: object) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and 0 <= v < _U64 else None


def stamp(kind: str, payload: bytes, recv_ns: int) -> tuple[int, int]:
    """``(publish_time, sequence)`` of one message of this kind (see the module table)."""
    if kind in ("alive", "state", "truth"):  # batches are stored without unpacking: each row carries its own times
        return recv_ns, 0
    try:
        d = msgpack.unpackb(payload)
    except Exception:  # not msgpack: nothing to take a stamp from
        return recv_ns, 0
    if not isinstance(d, dict):
        return recv_ns, 0
    if kind == "wave":
        t, seq = d.get("t"), d.get("seq")
    else:
        t, seq = d.get("t_ns"), None
    t, seq = _u64(t), _u64(seq)
    return (recv_ns if t is None else t), (0 if seq is None else seq % _U32)


@dataclass(frozen=True)
class ChannelSpec:
    """How a channel is declared: message encoding and (optionally) a JSON schema."""

    encoding: str
    schema_name: str = ""
    schema: dict | None = None


def msgpack_spec(topic: str, first_payload: bytes) -> ChannelSpec:
    """The recorder's choice: msgpack for our keys; for foreign payloads whatever they parse as."""
    kind = kind_of(topic)
    if kind == "alive":
        return ChannelSpec(MessageEncoding.JSON, "wavetele.Alive", ALIVE_SCHEMA)
    if kind != "other":
        return ChannelSpec(MessageEncoding.MessagePack)
    try:
        msgpack.unpackb(first_payload)
        return ChannelSpec(MessageEncoding.MessagePack)
    except Exception:
        pass
    try:
        json.loads(first_payload)
        return ChannelSpec(MessageEncoding.JSON)
    except ValueError:
        return ChannelSpec("application/octet-stream")


@dataclass
class McapSink:
    """A topic-keyed MCAP writer: a channel per topic registered on first sight, zstd chunks.

    ``spec(topic, first_payload)`` decides each channel's encoding and schema. Every write
    call goes to the underlying file; callers decide when to :meth:`flush` (a finished chunk
    is what survives a SIGKILL).
    """

    output: IO[bytes]
    spec: Callable[[str, bytes], ChannelSpec] = msgpack_spec
    chunk_size: int = 256 * 1024
    counts: dict[str, int] = field(default_factory=dict)
    _writer: ChunkedWriter = field(init=False, repr=False)
    _channels: dict[str, int] = field(default_factory=dict, repr=False)
    _schemas: dict[tuple[str, bytes], int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._writer = ChunkedWriter(self.output, chunk_size=self.chunk_size, library=LIBRARY)

    @classmethod
    def create(cls, path: Path, **kw) -> McapSink:
        return cls(path.open("wb"), **kw)

    def channel(self, topic: str, first_payload: bytes = b"") -> int:
        cid = self._channels.get(topic)
        if cid is None:
            spec = self.spec(topic, first_payload)
            schema_id = 0
            if spec.schema is not None:
                data = json.dumps(spec.schema, separators=(",", ":")).encode()
                schema_id = self._schemas.get((spec.schema_name, data), 0)  # one record per distinct schema, not per name
                if not schema_id:
                    schema_id = self._writer.register_schema(spec.schema_name, SchemaEncoding.JSONSchema, data)
                    self._schemas[spec.schema_name, data] = schema_id
            cid = self._channels[topic] = self._writer.register_channel(topic, spec.encoding, schema_id)
            self.counts[topic] = 0
        return cid

    def write(self, topic: str, log_ns: int, data: bytes, publish_ns: int | None = None, sequence: int = 0) -> None:
        cid = self._channels.get(topic) or self.channel(topic, data)
        self._writer.add_message(cid, log_ns, data, log_ns if publish_ns is None else publish_ns, sequence)
        self.counts[topic] += 1

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.add_metadata(name, values)

    def attachment(self, name: str, media_type: str, data: bytes, log_ns: int, create_ns: int = 0) -> None:
        self._writer.add_attachment(create_ns, log_ns, name, media_type, data)

    def flush(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        """Write the summary and index, then close the file."""
        self._writer.finish()
        self.output.close()
