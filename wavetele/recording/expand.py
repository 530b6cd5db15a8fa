"""From the batches in a file back to one message per fact, on the keys a reader expects.

The recorder stores each producer's batches as they came (``wavetele.common.batch``): a station's
``state/<role>`` batch holds its telemetry rows and the wave packets it sent; netem's
``netem/truth`` batch its truth rows. Expanded:

| stored | becomes | log time |
|---|---|---|
| ``state/<role>`` batch | one telemetry map per row on ``state/<role>`` | the row's ``t_ns`` |
| ``state/<role>`` batch ``sent`` | one wave packet per entry on ``<dir>/sent`` | the packet's send stamp ``t`` |
| ``netem/truth`` batch | one truth map per row on ``netem/truth`` | ``release_ns``, else ``arrival_ns`` |
| a delivered truth row | the packet it delivered on ``<dir>/recv`` (its bytes as sent) | ``release_ns`` |

Each packet is recorded once, as sent; what netem did with it is its truth row, so ``recv`` is
rebuilt from the two. Messages that are not batches (older recordings, other keys) stay as they are.
"""

from __future__ import annotations

import bisect
from collections import defaultdict
from collections.abc import Iterable
from typing import NamedTuple

import msgpack

from wavetele.common.batch import unpack_batch
from wavetele.common.packets import M2S

__all__ = ["RawMessage", "expand"]

_U32 = 1 << 32


class RawMessage(NamedTuple):
    """One message: its topic, times, sequence and payload bytes."""

    topic: str
    log_ns: int
    publish_ns: int
    sequence: int
    data: bytes


def _int(v: object) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) else None


def expand(messages: Iterable[RawMessage], kinds: dict[str, str]) -> dict[str, list[RawMessage]]:
    """Every message by topic, batches expanded (see the module doc), each topic in log-time order.

    ``kinds`` gives each stored topic's kind (``wavetele.recording.layout.kind_of``)."""
    out: dict[str, list[RawMessage]] = defaultdict(list)
    sent: dict[tuple[str, int], list[tuple[int, bytes]]] = defaultdict(list)  # (sent topic, seq) → [(t, bytes)]
    delivered: list[tuple[str, int, int, int]] = []  # (sent topic, seq, arrival_ns, release_ns)
    pack = msgpack.packb
    for m in messages:
        kind = kinds.get(m.topic)
        batch = unpack_batch(m.data) if kind in ("state", "truth") else None
        if batch is None:
            out[m.topic].append(m)
            continue
        prefix = m.topic[: m.topic.rfind("/state/") + 1] if kind == "state" else m.topic[: m.topic.rfind("/netem/") + 1]
        for d in batch.maps():
            if kind == "state":
                t = _int(d.get("t_ns"))
                seq = _int(d.get("tick")) or 0
            else:
                t = _int(d.get("release_ns")) or _int(d.get("arrival_ns"))
                seq = _int(d.get("seq")) or 0
                key, release, arrival = d.get("key"), _int(d.get("release_ns")), _int(d.get("arrival_ns"))
                if d.get("fate") == "delivered" and isinstance(key, str) and release is not None and arrival is not None:
                    delivered.append((key, seq, arrival, release))
            t = m.log_ns if t is None else t
            out[m.topic].append(RawMessage(m.topic, t, t, seq % _U32, pack(d)))
        for data in batch.sent:
            p = _packet_head(data)
            if p is None:
                continue
            direction, seq, t = p
            topic = f"{prefix}{'m2s' if direction == M2S else 's2m'}/sent"
            out[topic].append(RawMessage(topic, t, t, seq % _U32, data))
            sent[(topic, seq)].append((t, data))
    for key, seq, arrival, release in delivered:
        data = _sent_before(sent.get((key, seq)), arrival)
        if data is not None and key.endswith("/sent"):
            topic = key[: -len("sent")] + "recv"
            out[topic].append(RawMessage(topic, release, release, seq % _U32, data))
    for msgs in out.values():
        msgs.sort(key=lambda x: x.log_ns)
    return dict(out)


def _packet_head(data: bytes) -> tuple[int, int, int] | None:
    """(direction, seq, send stamp) of a wave packet, None if it is not one."""
    try:
        d = msgpack.unpackb(data, raw=False)
    except Exception:
        return None
    if not isinstance(d, dict):
        return None
    direction, seq, t = _int(d.get("dir")), _int(d.get("seq")), _int(d.get("t"))
    return None if direction is None or seq is None or t is None else (direction, seq, t)


def _sent_before(candidates: list[tuple[int, bytes]] | None, arrival_ns: int) -> bytes | None:
    """The packet with this seq sent last before it arrived (a restarted sender reuses seq numbers)."""
    if not candidates:
        return None
    if len(candidates) == 1:
        return candidates[0][1]
    candidates.sort(key=lambda c: c[0])
    i = bisect.bisect_right([c[0] for c in candidates], arrival_ns) - 1
    return candidates[max(i, 0)][1]
