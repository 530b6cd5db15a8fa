"""From what a session publishes for its recording to what the live view sends a viewer, decimated.

The view hears what the recorder hears (``SessionKeys.recorded``), never a wave key and never
anything per tick: each station's ``state/<role>`` batch (every 20 ms, one telemetry row per tick),
netem's ``netem/truth`` batch (one row per packet fate), ``netem/state`` and ``meta/<role>`` once a
second, and the liveliness tokens. A viewer cannot take 1 kHz per station (a Plot redraws at the
display's rate, and 2 000 JSON messages a second would cost the view more CPU than a station), so:

| in | out (topic ``/`` + the key, as ``wavetele export --foxglove`` names it) | rate |
|---|---|---|
| ``state/<role>`` rows | one row every ``1/rate_hz`` of the rows' own ``t_ns``, as ``json_value`` makes it | 50 Hz per station by default |
| ``netem/truth`` rows | one row per direction and fate every ``1/rate_hz`` (with ``applied_delay_s``) | ≤ 50 Hz each |
| ``netem/state``, ``meta/<role>`` | every message | 1 Hz each |
| a liveliness change | ``alive/<role>`` ``{"alive": …}``, and a ``foxglove.Log`` line on ``log`` | on change |
| ``log/<role>`` (a process's ``logging`` record) | a ``foxglove.Log`` line on ``log`` (``name``: the process, its level) | as logged |
| a line of ``DIR/<role>.log`` (``--logs``) | a ``foxglove.Log`` line on ``log`` (``name``: the file's role) | as written |

Decimation keeps whole rows, never averages: every value shown is one a station had at that
tick. The grid runs on the rows' clock, so the rate depends neither on batch size nor on
arrival jitter. Each topic's schema is made from its first message, by the export's rules
(``wavetele.analysis.foxglove``), and checked against Foxglove's parser rules; a state field
that is not a number yet in the first row (NaN before the first estimate) is still declared.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import msgpack

from wavetele.analysis.foxglove import LOG_SCHEMA, json_value, log_from_payload, log_record, schema_for
from wavetele.analysis.foxglove_rules import foxglove_schema_errors
from wavetele.common.batch import unpack_batch
from wavetele.common.keys import suffix_of
from wavetele.recording.layout import kind_of
from wavetele.view.server_args import DEFAULT_RATE_HZ  # one row per 20 ms station batch: smooth in a Plot

__all__ = ["DEFAULT_RATE_HZ", "Decimator", "LiveFeed", "LiveMessage", "level_of", "log_topic"]


def log_topic(session: str) -> str:
    """The one topic every log line goes to (a Log panel renders one topic, as ROS's ``/rosout``)."""
    return f"/wavetele/{session}/log"


@dataclass(frozen=True, slots=True)
class LiveMessage:
    """One message for the viewer: its topic, time (ns since the epoch) and JSON value."""

    topic: str
    log_ns: int
    value: dict[str, Any]


class Decimator:
    """Keeps one item per stream every ``period_ns`` of the items' own times, on a fixed grid."""

    def __init__(self, period_ns: int):
        if period_ns <= 0:
            raise ValueError(f"period must be positive, not {period_ns} ns")
        self.period_ns = period_ns
        self._due: dict[object, int] = {}

    def keep(self, stream: object, t_ns: int) -> bool:
        due = self._due.get(stream)
        p = self.period_ns
        if due is not None and due - 2 * p <= t_ns < due:  # within this period, or a little behind it (out of order)
            return False
        # on the grid while the stream keeps up; a gap or a step back (a stall, a restart, a clock step) starts a new grid
        self._due[stream] = due + p if due is not None and due <= t_ns < due + p else t_ns + p
        return True


_ERROR = re.compile(r"\b(error|traceback|exception|fatal)\b", re.IGNORECASE)
_WARNING = re.compile(r"\bwarn(ing)?\b", re.IGNORECASE)


def level_of(line: str) -> str:
    """A ``foxglove.Log`` level for a line a process printed: it says so itself, or it is info."""
    if _ERROR.search(line):
        return "error"
    if _WARNING.search(line):
        return "warning"
    return "info"


def _number_or_zero(v: object) -> object:
    return 0.0 if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


@dataclass
class LiveFeed:
    """Samples in, :class:`LiveMessage` s out; the schema of each topic in :attr:`schemas` from its first message."""

    session: str
    rate_hz: float = DEFAULT_RATE_HZ
    schemas: dict[str, dict] = field(default_factory=dict)  # topic → its JSON schema, set at its first message
    rows_in: Counter = field(default_factory=Counter)  # per key: rows (or messages) heard
    sent: Counter = field(default_factory=Counter)  # per topic: messages made
    batches_missed: Counter = field(default_factory=Counter)  # per key: gaps in the batches' seq (the view's ring overflowed)
    undecodable: Counter = field(default_factory=Counter)  # per key: payloads that are not what the key carries
    _decimate: Decimator = field(init=False)
    _next_seq: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"rate must be positive, not {self.rate_hz} Hz")
        self._decimate = Decimator(round(1e9 / self.rate_hz))

    @property
    def log_topic(self) -> str:
        return log_topic(self.session)

    # --- in --------------------------------------------------------------------------------------
    def sample(self, key: str, recv_ns: int, data: bytes) -> list[LiveMessage]:
        """One Zenoh sample of a recorded key (``wavetele/<session>/…``) → what to publish."""
        kind = kind_of(key)
        if kind in ("state", "truth"):
            return self._batch(key, kind, data)
        try:
            value = msgpack.unpackb(data, raw=False, strict_map_key=False)
        except Exception:
            self.undecodable[key] += 1
            return []
        self.rows_in[key] += 1
        if kind == "log":
            record = log_from_payload(value, recv_ns)
            if record is None:
                self.undecodable[key] += 1
                return []
            return [self._log_message(record)]
        t = value.get("t_ns") if isinstance(value, dict) else None
        log_ns = t if isinstance(t, int) and not isinstance(t, bool) and t > 0 else recv_ns
        rest = suffix_of(key)
        name = rest.split("/", 1)[-1] if kind == "meta" else rest if kind == "other" else ""
        return [self._message("/" + key, log_ns, kind, json_value(kind, value), name)]

    def alive(self, key: str, alive: bool, t_ns: int) -> list[LiveMessage]:
        """A liveliness change of ``alive/<role>``: the Alive message and its log line (as the export writes them)."""
        role = key.rsplit("/", 1)[-1]
        text = f"{role} is {'alive' if alive else 'gone'} (liveliness)"
        return [
            self._message("/" + key, t_ns, "alive", {"alive": alive}),
            self.log(t_ns, "info" if alive else "warning", text, role),
        ]

    def log(self, t_ns: int, level: str, text: str, name: str) -> LiveMessage:
        """One ``foxglove.Log`` line on :attr:`log_topic`."""
        return self._log_message(log_record(t_ns, level, text, name))

    def _log_message(self, record: dict) -> LiveMessage:
        topic = self.log_topic
        self.schemas.setdefault(topic, LOG_SCHEMA)
        self.sent[topic] += 1
        ts = record["timestamp"]
        return LiveMessage(topic, ts["sec"] * 1_000_000_000 + ts["nsec"], record)

    # --- batches ---------------------------------------------------------------------------------
    def _batch(self, key: str, kind: str, data: bytes) -> list[LiveMessage]:
        batch = unpack_batch(data)
        if batch is None:
            self.undecodable[key] += 1
            return []
        expected = self._next_seq.get(key)
        if expected is not None and batch.seq > expected:
            self.batches_missed[key] += batch.seq - expected
        self._next_seq[key] = batch.seq + 1
        self.rows_in[key] += len(batch.rows)
        names = batch.names
        topic = "/" + key
        out: list[LiveMessage] = []
        keep = self._decimate.keep
        if kind == "state":
            if "t_ns" not in names:
                return out
            it = names.index("t_ns")
            role = key.rsplit("/", 1)[-1]
            for row in batch.rows:
                t = row[it] if it < len(row) else None
                if isinstance(t, int) and keep(key, t):
                    d = dict(zip(names, row, strict=False))
                    if topic not in self.schemas:  # every field declared, even one that is not a number yet
                        filled = {k: _number_or_zero(v) for k, v in d.items()}
                        self._schema(topic, schema_for("state", json_value("state", filled), role))
                    out.append(self._message(topic, t, kind, json_value("state", d)))
            return out
        idx = {n: i for i, n in enumerate(names)}
        i_dir, i_fate, i_rel, i_arr = (idx.get(n) for n in ("dir", "fate", "release_ns", "arrival_ns"))
        for row in batch.rows:
            n = len(row)
            t = row[i_rel] if i_rel is not None and i_rel < n else None
            if not isinstance(t, int):
                t = row[i_arr] if i_arr is not None and i_arr < n else None
            if not isinstance(t, int):
                continue
            stream = (
                key,
                row[i_dir] if i_dir is not None and i_dir < n else None,
                row[i_fate] if i_fate is not None and i_fate < n else None,
            )
            if keep(stream, t):
                out.append(self._message(topic, t, kind, json_value("truth", dict(zip(names, row, strict=False)))))
        return out

    # --- out -------------------------------------------------------------------------------------
    def _schema(self, topic: str, schema: dict) -> None:
        errors = foxglove_schema_errors(schema, schema["title"])
        if errors:  # built to the rules (as the export's): this is a bug here, not a bad input
            raise AssertionError(f"{topic}: schema Foxglove would reject: {'; '.join(errors)}")
        self.schemas[topic] = schema

    def _message(self, topic: str, log_ns: int, kind: str, value: dict, name: str = "") -> LiveMessage:
        if topic not in self.schemas:
            self._schema(topic, schema_for(kind, value, name))
        self.sent[topic] += 1
        return LiveMessage(topic, log_ns, value)

    def summary(self) -> dict:
        """Counters for the exit summary: heard, sent, missed, undecodable."""
        return {
            "session": self.session,
            "rate_hz": self.rate_hz,
            "rows_in": dict(self.rows_in),
            "sent": dict(self.sent),
            "batches_missed": dict(self.batches_missed),
            "undecodable": dict(self.undecodable),
        }
