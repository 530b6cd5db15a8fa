"""Our chunked MCAP writer against mcap's own: the same calls read back the same file, CRCs and indexes valid."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from wavetele.recording.writer import ChunkedWriter


def _script(seed: int) -> list[tuple]:
    """Calls in the order a recorder makes them: channels on first sight, messages out of log-time order, metadata."""
    rng = random.Random(seed)
    calls: list[tuple] = [("schema", "wavetele.Alive", "jsonschema", b'{"type":"object"}')]
    topics: list[str] = []
    t = 1_000_000_000
    for i in range(3000):
        if not topics or rng.random() < 0.003:
            topics.append(f"wavetele/s/k{len(topics)}")
            calls.append(("channel", topics[-1], "msgpack", 1 if len(topics) == 2 else 0))
        t += rng.randrange(0, 400_000)
        jitter = rng.randrange(-300_000, 300_000)
        data = rng.randbytes(rng.randrange(0, 300))
        calls.append(("message", rng.randrange(len(topics)) + 1, max(0, t + jitter), data, t - 5, i % 2**32))
        if i % 700 == 0:
            calls.append(("metadata", f"meta/{i}", {"role": "master", "i": str(i)}))
        if i == 1500:
            calls.append(("attachment", 7, t, "scenario.toml", "application/toml", b"[run]\nname = 'x'\n"))
        if i % 1000 == 999:
            calls.append(("flush",))
    return calls


def _play(writer, calls) -> None:
    for call in calls:
        name, args = call[0], call[1:]
        if name == "schema":
            writer.register_schema(*args)
        elif name == "channel":
            writer.register_channel(*args)
        elif name == "message":
            writer.add_message(*args)
        elif name == "metadata":
            writer.add_metadata(*args)
        elif name == "attachment":
            writer.add_attachment(*args)
        else:
            writer.flush()
    writer.finish()


def _ours(calls, chunk_size: int) -> bytes:
    out = io.BytesIO()
    _play(ChunkedWriter(out, chunk_size=chunk_size, library="test"), calls)
    return out.getvalue()


def _theirs(calls, chunk_size: int) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="", library="test")
    _play(w, calls)
    return out.getvalue()


def _content(data: bytes) -> dict:
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    summary = reader.get_summary()
    stats = summary.statistics
    messages = [
        (ch.topic, ch.message_encoding, ch.schema_id, m.log_time, m.publish_time, m.sequence, m.data)
        for _, ch, m in reader.iter_messages(log_time_order=True)
    ]
    return {
        "messages": messages,
        "channels": {c.id: (c.topic, c.message_encoding, c.schema_id) for c in summary.channels.values()},
        "schemas": {s.id: (s.name, s.encoding, s.data) for s in summary.schemas.values()},
        "metadata": [(m.name, dict(m.metadata)) for m in reader.iter_metadata()],
        "attachments": [(a.name, a.media_type, a.log_time, a.create_time, a.data) for a in reader.iter_attachments()],
        "stats": (
            stats.message_count,
            stats.schema_count,
            stats.channel_count,
            stats.attachment_count,
            stats.metadata_count,
            stats.message_start_time,
            stats.message_end_time,
            dict(stats.channel_message_counts),
        ),
    }


@pytest.mark.parametrize(("seed", "chunk_size"), [(1, 1 << 20), (2, 4096), (3, 300)])
def test_reads_back_exactly_as_mcaps_own_writer(seed, chunk_size):
    calls = _script(seed)
    ours, theirs = _content(_ours(calls, chunk_size)), _content(_theirs(calls, chunk_size))
    assert ours == theirs
    assert len(ours["messages"]) == 3000


def test_every_record_streams_with_valid_crcs_and_the_indexes_point_at_messages():
    calls = _script(4)
    data = _ours(calls, 2048)
    kinds = [type(r).__name__ for r in StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records]
    assert kinds[0] == "Header" and kinds[-1] == "Footer" and "DataEnd" in kinds
    assert kinds.count("MessageIndex") > 0 and kinds.count("Chunk") > 3
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == kinds.count("Chunk")
    for ci in summary.chunk_indexes:  # each chunk index names the chunk's place and its message indexes'
        assert data[ci.chunk_start_offset] == 0x06
        assert all(data[off] == 0x07 for off in ci.message_index_offsets.values())


def test_a_chunk_without_messages_is_not_written_and_its_channels_wait_for_one():
    out = io.BytesIO()
    w = ChunkedWriter(out, chunk_size=1 << 20)
    w.register_channel("a", "json", 0)
    w.flush()
    w.add_message(1, 5, b"{}", 5)
    w.finish()
    records = list(StreamReader(io.BytesIO(out.getvalue()), emit_chunks=True, validate_crcs=True).records)
    assert sum(type(r).__name__ == "Chunk" for r in records) == 1
    assert [m.log_time for _, _, m in make_reader(io.BytesIO(out.getvalue())).iter_messages()] == [5]


def test_an_empty_file_is_still_valid():
    out = io.BytesIO()
    ChunkedWriter(out, chunk_size=1024).finish()
    summary = make_reader(io.BytesIO(out.getvalue()), validate_crcs=True).get_summary()
    assert summary.statistics.message_count == 0 and not summary.chunk_indexes
