"""Batches: the records one producer has for the recording, about a hundred messages a second instead of thousands.

Every message beyond the wave packets costs CPU at the sender, in Zenoh and at the recorder, so a
station's telemetry rows (one per tick), the wave packets it sent in those ticks, and netem's
truth records (one per packet fate) travel in batches, one message per stream every few ms:

| field | what |
|---|---|
| ``seq`` | the batch's number in its stream, from 0: a gap is a lost batch |
| ``first`` | how many records of the stream came before this batch: a gap is countable in records |
| ``names`` | the column names of ``rows`` |
| ``rows`` | the records, each a list in ``names`` order |
| ``sent`` | (stations) the wave packets sent in these ticks, each the bytes as put on the wire |

The recorder stores each batch as it came (without unpacking it); the reader
(``wavetele.recording.reader``) turns it back into one map per record.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgpack

__all__ = ["Batch", "is_batch", "pack_batch", "unpack_batch"]


@dataclass(frozen=True, slots=True)
class Batch:
    seq: int
    first: int
    names: tuple[str, ...]
    rows: list[list[Any]]
    sent: list[bytes]

    def maps(self) -> list[dict[str, Any]]:
        """Each row as a map of its names."""
        names = self.names
        return [dict(zip(names, row, strict=False)) for row in self.rows]


def pack_batch(seq: int, first: int, names: tuple[str, ...], rows: list, sent: list[bytes] | None = None) -> bytes:
    d: dict[str, Any] = {"seq": seq, "first": first, "names": names, "rows": rows}
    if sent is not None:
        d["sent"] = sent
    return msgpack.packb(d, use_bin_type=True)


def is_batch(d: object) -> bool:
    """A decoded payload that is a batch (older recordings hold one map per record instead)."""
    return isinstance(d, dict) and isinstance(d.get("rows"), list) and isinstance(d.get("names"), list) and "seq" in d


def unpack_batch(data: bytes) -> Batch | None:
    """The batch in ``data``, or None if it is not one (not msgpack, or another shape)."""
    try:
        d = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:
        return None
    if not is_batch(d):
        return None
    seq, first = d.get("seq"), d.get("first", 0)
    if not isinstance(seq, int) or not isinstance(first, int):
        return None
    rows = [r for r in d["rows"] if isinstance(r, list)]
    sent = [s for s in d.get("sent", []) if isinstance(s, bytes)]
    return Batch(seq, first, tuple(str(n) for n in d["names"]), rows, sent)
