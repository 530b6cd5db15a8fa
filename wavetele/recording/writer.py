"""A chunked, indexed MCAP writer whose cost per message is one ``struct.pack`` (the recorder's hot path).

mcap's own ``Writer`` builds a ``Message`` dataclass, updates its statistics and appends an index
tuple for every message: 5.9 µs per wave packet here, two thirds of the writer thread's work.
This writer packs the Message record straight into the open chunk and keeps each channel's
message index as a flat ``array('Q')`` of (log time, offset) pairs, from which the chunk's
times, the index records and the statistics are all derived when the chunk closes.
The rare records (schemas, channels, metadata, attachments, the summary) go through mcap's
own record classes; files are read back with mcap's reader (tests/recording).
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from wavetele.recording.mcap_file import MAGIC

__all__ = ["ChunkedWriter"]

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_FIXED = _MESSAGE.size - 9  # the record's length counts what follows its opcode and length fields
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start, end, uncompressed size, uncompressed crc
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, entries' byte length
_COMPRESSION = b"zstd"
_BIG_ENDIAN = sys.byteorder == "big"


class _Serialised:
    """Records already serialised, written like a record object."""

    def __init__(self, data: bytearray) -> None:
        self.data = data

    def write(self, out: RecordBuilder) -> None:
        out.write(self.data)


class ChunkedWriter:
    """Writes one MCAP file: zstd chunks with message indexes, a summary with every index at :meth:`finish`.

    The same calls as the subset of ``mcap.writer.Writer`` that :class:`wavetele.recording.layout.McapSink`
    uses. :meth:`flush` closes the chunk in progress, so what was written survives a kill.
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int, profile: str = "", library: str = "") -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._pos = 0  # bytes written to the stream
        self._buf = bytearray()  # the open chunk's records
        self._index: dict[int, array] = {}  # channel id → flat (log time, offset in chunk) pairs
        self._compressor = zstandard.ZstdCompressor()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        # each chunk's index record, serialised when the chunk closes: as objects a 1 kHz run's
        # indexes (one chunk a second) kept 24 more Python blocks alive every second: +12 936 over soak M's 9 minutes
        self._chunk_indexes = bytearray()
        self._chunk_count = 0
        self._message_times: tuple[int, int] | None = None  # the earliest and latest log time of any chunk
        self._metadata_indexes: list[MetadataIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._message_counts: dict[int, int] = {}
        self._out = RecordBuilder()
        self._write(MAGIC)
        Header(profile=profile, library=library).write(self._out)
        self._write_out()

    # --- the data section ------------------------------------------------------------------
    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._into_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(
            id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding, metadata={}, schema_id=schema_id
        )
        self._channels.append(channel)
        self._into_chunk(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        buf = self._buf
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        index.append(log_time)
        index.append(len(buf))
        buf += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, publish_time)
        buf += data
        if len(buf) >= self._chunk_size:
            self._close_chunk()

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        Metadata(name=name, metadata=values).write(self._out)
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=self._out.count, name=name))
        self._write_out()

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data).write(self._out)
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=self._pos,
                length=self._out.count,
                log_time=log_time,
                create_time=create_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )
        self._write_out()

    def flush(self) -> None:
        """Close the chunk in progress (if it holds a message) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    # --- the end ---------------------------------------------------------------------------
    def finish(self) -> None:
        """The last chunk, the summary (schemas, channels, statistics, every index) and the footer; the stream stays open."""
        self._close_chunk()
        DataEnd(data_section_crc=0).write(self._out)
        self._write_out()
        summary_start = self._pos
        out = RecordBuilder()
        offsets = []
        stats = Statistics(
            message_count=sum(self._message_counts.values()),
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes),
            chunk_count=self._chunk_count,
            message_start_time=(self._message_times or (0, 0))[0],
            message_end_time=(self._message_times or (0, 0))[1],
            channel_message_counts=self._message_counts,
        )
        groups = (
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, [_Serialised(self._chunk_indexes)]),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        )
        for opcode, records in groups:
            start = out.count
            for record in records:
                record.write(out)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start, group_length=out.count - start))
        offset_start = summary_start + out.count
        for offset in offsets:
            offset.write(out)
        summary = out.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
        self._write(summary)
        Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc).write(self._out)
        self._write_out()
        self._write(MAGIC)
        self._stream.flush()

    # --- helpers ---------------------------------------------------------------------------
    def _into_chunk(self, record: Schema | Channel) -> None:
        """Schemas and channels go into the chunk of their first message, so a file cut short still names its channels."""
        out = RecordBuilder()
        record.write(out)
        self._buf += out.end()

    def _close_chunk(self) -> None:
        if not self._index:
            return  # no message yet: any schema or channel records stay for the chunk that has one
        data, indexes = self._buf, self._index
        self._buf, self._index = bytearray(), {}
        start = min(min(ix[0::2]) for ix in indexes.values())
        end = max(max(ix[0::2]) for ix in indexes.values())
        compressed = self._compressor.compress(data)
        head = _CHUNK_HEAD.pack(
            Opcode.CHUNK, 8 * 3 + 4 + 4 + len(_COMPRESSION) + 8 + len(compressed), start, end, len(data), zlib.crc32(data)
        )
        chunk_start = self._pos
        self._write(head + struct.pack("<I", len(_COMPRESSION)) + _COMPRESSION + struct.pack("<Q", len(compressed)))
        self._write(compressed)
        chunk_length = self._pos - chunk_start
        index_offsets = {}
        for cid in sorted(indexes):
            ix = indexes[cid]
            if _BIG_ENDIAN:
                ix.byteswap()
            entries = ix.tobytes()
            index_offsets[cid] = self._pos
            self._write(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(entries), cid, len(entries)) + entries)
            self._message_counts[cid] = self._message_counts.get(cid, 0) + len(ix) // 2
        out = RecordBuilder()
        ChunkIndex(
            message_start_time=start,
            message_end_time=end,
            chunk_start_offset=chunk_start,
            chunk_length=chunk_length,
            message_index_offsets=index_offsets,
            message_index_length=self._pos - chunk_start - chunk_length,
            compression=_COMPRESSION.decode(),
            compressed_size=len(compressed),
            uncompressed_size=len(data),
        ).write(out)
        self._chunk_indexes += out.end()
        self._chunk_count += 1
        times = self._message_times
        self._message_times = (start, end) if times is None else (min(times[0], start), max(times[1], end))

    def _write_out(self) -> None:
        self._write(self._out.end())

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)
