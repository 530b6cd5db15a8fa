"""The Python API to a recording: typed messages, numeric fields as arrays, the analysis series.

```python
from wavetele.recording.reader import Recording

rec = Recording("recordings/sample.mcap")
for m in rec.messages(keys="m2s/recv", start=4.0, end=4.1):   # seconds from the first message
    print(m.log_ns, m.value.seq, m.value.w)                   # a WavePacket
x_s = rec.array("state/slave", "x")                           # one float per tick (n×dof for n DOF)
series = rec.series()                                         # the same dict ``wavetele sim`` makes
```

Keys are globs (``fnmatch``: ``*`` also crosses ``/``) matched against the whole topic
(``wavetele/<session>/state/slave``) or the part below the session (``state/slave``).
"""

from __future__ import annotations

import fnmatch
import heapq
import json
import tomllib
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import msgpack
import numpy as np

from wavetele.common.config import ConfigError
from wavetele.common.packets import decode
from wavetele.common.scenario import Scenario, scenario_from_dict
from wavetele.recording.expand import RawMessage, expand
from wavetele.recording.layout import kind_of, session_of, suffix_of
from wavetele.recording.mcap_file import RecordingError, guard, open_indexed

__all__ = ["ChannelInfo", "RawMessage", "Record", "Recording", "decode_value", "select_topics"]

# WavePacket attribute → wire key, so ``array("m2s/sent", "send_ns")`` and ``array(…, "t")`` both work
_WAVE_FIELDS = {
    "session": "sid",
    "direction": "dir",
    "incarnation": "inc",
    "send_ns": "t",
    "e_wave": "ew",
    "e_in": "ei",
    "e_out": "eo",
    "flags": "f",
}
_ENVELOPE = ("log_ns", "publish_ns", "sequence")


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    id: int
    topic: str
    key: str  # the topic below wavetele/<session>/
    kind: str
    encoding: str
    count: int


@dataclass(frozen=True, slots=True)
class Record:
    """One decoded message: ``value`` is a WavePacket (valid wave packets), a dict (telemetry, truth,
    meta, alive, other maps), or the raw bytes/object when the payload is not what its kind expects."""

    topic: str
    key: str
    kind: str
    log_ns: int
    publish_ns: int
    sequence: int
    value: object


def select_topics(topics: Iterable[str], patterns: str | Iterable[str] | None, exclude: Iterable[str] = ()) -> list[str]:
    """The topics matching any of ``patterns`` (all if None) and none of ``exclude`` (see module doc)."""
    pats = [patterns] if isinstance(patterns, str) else (None if patterns is None else list(patterns))
    ex = list(exclude)

    def hit(topic: str, globs: list[str]) -> bool:
        rest = suffix_of(topic)
        return any(fnmatch.fnmatchcase(topic, g) or fnmatch.fnmatchcase(rest, g) for g in globs)

    return [t for t in topics if (pats is None or hit(t, pats)) and not hit(t, ex)]


def decode_value(kind: str, encoding: str, data: bytes) -> object:
    """The payload as the object its kind promises (see :class:`Record`)."""
    if encoding == "json":
        try:
            return json.loads(data)
        except ValueError:
            return data
    if encoding != "msgpack":
        return data
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:  # a foreign or damaged payload stays bytes
        return data
    if kind == "wave" and isinstance(obj, dict):
        w = obj.get("w")
        if isinstance(obj.get("sid"), str) and isinstance(obj.get("dir"), int) and isinstance(w, list):
            res = decode(data, session=obj["sid"], direction=obj["dir"], dof=len(w))
            if res.packet is not None:
                return res.packet
    return obj


class Recording:
    """A finished (indexed) MCAP recording; a truncated one raises a :class:`RecordingError` saying how to recover it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        with open_indexed(self.path) as (reader, summary):
            stats = summary.statistics
            self.start_ns: int = stats.message_start_time
            self.end_ns: int = stats.message_end_time
            self.message_count: int = stats.message_count
            self.chunk_count: int = stats.chunk_count
            self.channels: dict[str, ChannelInfo] = {}
            for cid, ch in sorted(summary.channels.items()):
                count = stats.channel_message_counts.get(cid, 0)
                self.channels[ch.topic] = ChannelInfo(
                    cid, ch.topic, suffix_of(ch.topic), kind_of(ch.topic), ch.message_encoding, count
                )
            self.metadata: dict[str, dict[str, str]] = {}
            for m in guard(self.path, reader.iter_metadata()):
                self.metadata[m.name] = dict(m.metadata)  # a later record of the same name wins
            self.attachments: dict[str, bytes] = {a.name: a.data for a in guard(self.path, reader.iter_attachments())}
        self._cache: dict[str, list[RawMessage]] | None = None
        self.stored_topics: tuple[str, ...] = tuple(self.channels)  # the channels as the file has them
        if any(c.kind in ("state", "truth") for c in self.channels.values()):
            self._expand_batches()
        sessions = Counter(s for s in map(session_of, self.channels) if s is not None)
        self.session: str = sessions.most_common(1)[0][0] if sessions else ""

    def _expand_batches(self) -> None:
        """Batches become one message per fact (``wavetele.recording.expand``): channels, counts and times follow."""
        kinds = {t: c.kind for t, c in self.channels.items()}
        stored = self.channels
        cache = expand(self.stored(), kinds)
        next_id = max((c.id for c in stored.values()), default=0) + 1
        channels: dict[str, ChannelInfo] = {}
        for topic in sorted(set(stored) | set(cache)):
            old = stored.get(topic)
            if old is None:
                cid, next_id = next_id, next_id + 1
            else:
                cid = old.id
            channels[topic] = ChannelInfo(
                cid, topic, suffix_of(topic), kind_of(topic), old.encoding if old else "msgpack", len(cache.get(topic, []))
            )
            cache.setdefault(topic, [])
        self.channels, self._cache = channels, cache
        times = [ms[0].log_ns for ms in cache.values() if ms] + [ms[-1].log_ns for ms in cache.values() if ms]
        self.message_count = sum(len(ms) for ms in cache.values())
        if times:
            self.start_ns, self.end_ns = min(times), max(times)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0

    def topic(self, key: str) -> str:
        """The one topic a key (or glob) names; a clear error if none or several."""
        found = select_topics(self.channels, key)
        if len(found) != 1:
            have = ", ".join(c.key for c in self.channels.values())
            what = "no channel" if not found else f"{len(found)} channels ({', '.join(found)})"
            raise RecordingError(self.path, f"{key!r} matches {what}; channels here: {have}")
        return found[0]

    def scenario(self) -> Scenario | None:
        """The scenario the run used (the master's file, attached as scenario.toml), if recorded."""
        text = self.attachments.get("scenario.toml")
        if text is None:
            return None
        try:
            return scenario_from_dict(tomllib.loads(text.decode("utf-8")), source=f"{self.path}:scenario.toml")
        except (ValueError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{self.path}:scenario.toml", "", f"recorded scenario is not usable: {exc}") from None

    def _window(self, start: float | None, end: float | None) -> tuple[int | None, int | None]:
        a = None if start is None else self.start_ns + round(start * 1e9)
        b = None if end is None else self.start_ns + round(end * 1e9)
        return a, b

    def raw(
        self,
        keys: str | Iterable[str] | None = None,
        *,
        start: float | None = None,
        end: float | None = None,
        exclude: Iterable[str] = (),
    ) -> Iterator[RawMessage]:
        """Messages in log-time order, payload bytes as recorded; ``start``/``end`` in seconds from the first message."""
        topics = select_topics(self.channels, keys, exclude)
        if not topics:
            return
        a, b = self._window(start, end)
        if self._cache is not None:  # expanded batches: the messages are in memory, merged here in log-time order
            merged = heapq.merge(*(self._cache[t] for t in topics), key=lambda m: m.log_ns)
            yield from (m for m in merged if (a is None or m.log_ns >= a) and (b is None or m.log_ns < b))
            return
        yield from self.stored(topics, start=start, end=end)

    def stored(
        self, keys: str | Iterable[str] | None = None, *, start: float | None = None, end: float | None = None
    ) -> Iterator[RawMessage]:
        """The messages as the file stores them (batches as batches), in log-time order; keys match stored topics."""
        topics = select_topics(self.stored_topics, keys)
        a, b = self._window(start, end)
        with open_indexed(self.path) as (reader, _):
            for _, ch, m in guard(self.path, reader.iter_messages(topics=topics, starting_at=a, ending_before=b)):
                yield RawMessage(ch.topic, m.log_time, m.publish_time, m.sequence, m.data)

    def messages(
        self,
        keys: str | Iterable[str] | None = None,
        *,
        start: float | None = None,
        end: float | None = None,
        exclude: Iterable[str] = (),
    ) -> Iterator[Record]:
        """Decoded messages in log-time order (see :class:`Record`)."""
        for m in self.raw(keys, start=start, end=end, exclude=exclude):
            ch = self.channels[m.topic]
            value = decode_value(ch.kind, ch.encoding, m.data)
            yield Record(m.topic, ch.key, ch.kind, m.log_ns, m.publish_ns, m.sequence, value)

    def _by_topic(self, topic: str) -> list[RawMessage]:
        """Every message of a topic; the first call reads the whole file once and splits it by topic
        (decompressing each chunk once, not once per key). Holds the payload bytes in memory."""
        if self._cache is None:
            cache: dict[str, list[RawMessage]] = {t: [] for t in self.channels}
            for m in self.raw(None):
                cache[m.topic].append(m)
            self._cache = cache
        return self._cache.get(topic, [])

    def rows(self, key: str) -> list[tuple[RawMessage, dict]]:
        """Every map on one key with its envelope, in log-time order; payloads that are not maps are skipped."""
        topic = self.topic(key)
        if self.channels[topic].encoding == "json":
            unpack = json.loads
        else:
            unpack = partial(msgpack.unpackb, raw=False, strict_map_key=False)
        out = []
        for m in self._by_topic(topic):
            try:
                d = unpack(m.data)
            except Exception:  # not a map in this encoding: skipped, as is any non-map value
                continue
            if isinstance(d, dict):
                out.append((m, d))
        return out

    def maps(self, key: str) -> list[dict]:
        """Every map on one key, in log-time order (msgpack or JSON; the fast path, no typing)."""
        return [d for _, d in self.rows(key)]

    def table(self, key: str, fields: Iterable[str]) -> dict[str, np.ndarray]:
        """Several fields from the same messages (the valid maps of ``key``), envelope fields included."""
        rows = self.rows(key)
        out = {}
        for f in fields:
            if f in _ENVELOPE:
                out[f] = np.array([getattr(m, f) for m, _ in rows], dtype=np.int64)
            else:
                out[f] = _column([d for _, d in rows], f)
        return out

    def array(self, key: str, field: str) -> np.ndarray:
        """One numeric field of every message on ``key`` as an array (NaN where absent).

        ``field`` is a map key (``x``, ``t_ns``, ``release_ns``; for wave packets also the
        WavePacket names such as ``send_ns``), a vector field (``x`` of an n-DOF run, a packet's
        ``w``: an n×dof array), or ``log_ns`` / ``publish_ns`` / ``sequence``.
        """
        topic = self.topic(key)
        if field in _ENVELOPE:
            return np.array([getattr(m, field) for m in self._by_topic(topic)], dtype=np.int64)
        rows = self.maps(topic)
        ch = self.channels[topic]
        name = _WAVE_FIELDS.get(field, field) if ch.kind == "wave" and ch.encoding == "msgpack" else field
        if rows and name not in rows[0] and f"{name}.0" in rows[0]:
            cols = []
            while f"{name}.{len(cols)}" in rows[0]:
                cols.append(_column(rows, f"{name}.{len(cols)}"))
            return np.stack(cols, axis=1)
        if not any(name in r for r in rows[:100]) and rows:
            raise RecordingError(self.path, f"no field {field!r} on {topic}; fields: {', '.join(sorted(rows[0]))}")
        return _column(rows, name)

    def series(self) -> dict[str, np.ndarray]:
        """The per-tick series on the master's time axis, as ``wavetele sim`` makes it (see wavetele.recording.series)."""
        from wavetele.recording.series import build_series

        return build_series(self)


def _column(rows: list[dict], name: str) -> np.ndarray:
    values = [r.get(name) for r in rows]
    if any(isinstance(v, list) for v in values):
        width = max(len(v) for v in values if isinstance(v, list))
        return np.array([v if isinstance(v, list) and len(v) == width else [np.nan] * width for v in values], dtype=float)
    if values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64)
    return np.array([np.nan if v is None or isinstance(v, str) else v for v in values], dtype=float)
