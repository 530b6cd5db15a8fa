"""Reading delay traces as measurements are published: CSV with named columns, and ``ping -D`` logs.

Three layouts, each giving ``(times_s, values_s, lost)`` with times relative to the trace:

* **named CSV** (``value_column`` set): a header row names the columns; the time column holds
  seconds, milliseconds, microseconds, nanoseconds or ISO-8601 stamps, the value column a
  number in s, ms or µs; other columns are ignored; times start at 0 (the first row's time);
* **ping** (``ping -D`` output, detected by its ``[epoch]`` prefix): each reply gives an RTT at
  its send time (the stamp ping prints on arrival, minus the RTT); a sequence number with no
  reply (``no answer yet`` lines with ``-O``, an error line, or simply missing) is a lost
  sample placed between its neighbours by sequence number; duplicates (``DUP!``) are ignored;
* **legacy** ``time_s,value`` or one value per line (:func:`common.csvseries.read_series`).

Errors are :class:`ConfigError` naming the file, the line and, for a column, the names there are.
"""

from __future__ import annotations

import csv
import difflib
import math
import re
from datetime import datetime
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
from wavetele.common.config import ConfigError
from wavetele.common.csvseries import read_lines, read_series, sample_value

__all__ = ["TIME_UNITS", "VALUE_UNITS", "add_gaps", "is_ping_log", "read_ping", "read_trace", "read_trace_csv"]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
VALUE_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
_MISSING = ("", "lost", "nan", "-", "timeout")
_PING_LINE = re.compile(r"^\[(?P<ts>\d+(?:\.\d+)?)\]\s*(?P<rest>.*)$")
_SEQ = re.compile(r"icmp_seq=(?P<seq>\d+)")
_RTT = re.compile(r"time[=<](?P<rtt>\d+(?:\.\d+)?)\s*(?P<unit>ms|s|us|µs)?")


def is_ping_log(lines: list[str]) -> bool:
    """Whether a file looks like ``ping -D`` output (a bracketed epoch stamp on one of its first lines)."""
    return any(_PING_LINE.match(line.strip()) for line in lines[:20])


def read_trace(
    path: str | Path,
    *,
    fmt: str = "auto",
    time_column: str = "",
    time_unit: str = "s",
    value_column: str = "",
    value_unit: str = "s",
    interval_s: float = 1.0,
    column: str = "rtt",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times_s, values_s, lost)`` of a trace file in any of the module's layouts (``column``: what the values are)."""
    source, lines = read_lines(path, "trace file")
    if fmt == "ping" or (fmt == "auto" and is_ping_log(lines)):
        if column != "rtt":
            raise ConfigError(source, "column", 'a ping log holds round-trip times: set column = "rtt" (and split)')
        return read_ping(source, lines)
    if fmt != "values" and (value_column or time_column):
        if not value_column:
            raise ConfigError(source, "value_column", "time_column is set: name the value column too")
        return read_trace_csv(source, lines, time_column, time_unit, value_column, value_unit)
    if fmt == "csv-named":
        raise ConfigError(source, "value_column", "format 'csv-named' needs value_column (and time_column)")
    times, values, lost = read_series(path, interval_s=interval_s, scale=VALUE_UNITS[value_unit])
    return times * TIME_UNITS.get(time_unit, 1.0), values, lost


def _column(source: str, header: list[str], name: str, key: str) -> int:
    exact = [i for i, h in enumerate(header) if h == name]
    loose = [i for i, h in enumerate(header) if h.lower() == name.lower()]
    if exact or loose:
        return (exact or loose)[0]
    near = difflib.get_close_matches(name, header, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise ConfigError(source, key, f"no column {name!r} in the header (columns: {', '.join(header)}){hint}")


_EXACT_UNITS = {"s": Decimal(1), "ms": Decimal("1e-3"), "us": Decimal("1e-6"), "µs": Decimal("1e-6"), "ns": Decimal("1e-9")}


def _time(text: str, unit: str) -> Decimal:
    """An absolute time in seconds, exactly (epoch stamps do not fit a float to the µs); ValueError if unreadable."""
    if unit == "iso8601":
        stamp = datetime.fromisoformat(text.replace("Z", "+00:00") if text.endswith("Z") else text)
        whole = stamp.replace(microsecond=0).timestamp()
        return Decimal(int(whole)) + Decimal(stamp.microsecond) / Decimal(1_000_000)
    try:
        value = Decimal(text) * _EXACT_UNITS[unit]
    except InvalidOperation:
        raise ValueError(text) from None
    if not value.is_finite():
        raise ValueError(text)
    return value


def read_trace_csv(
    source: str, lines: list[str], time_column: str, time_unit: str, value_column: str, value_unit: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A CSV with a header naming its columns (``,``, ``;`` or tab separated; quotes allowed)."""
    body = [(n, line) for n, line in enumerate(lines, start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise ConfigError(source, "", "holds no usable samples")
    first = body[0][1]
    delimiter = "\t" if "\t" in first else ";" if ";" in first and "," not in first else ","
    rows = csv.reader([line for _, line in body], delimiter=delimiter)
    header = [h.strip() for h in next(rows)]
    vi = _column(source, header, value_column, "value_column")
    ti = _column(source, header, time_column, "time_column") if time_column else None
    times: list[Decimal] = []
    values: list[float] = []
    lost: list[bool] = []
    for (n, raw), cells in zip(body[1:], rows, strict=True):
        if len(cells) <= max(vi, ti or 0):
            raise ConfigError(source, f"line {n}", f"expected {len(header)} columns like the header, got {raw!r}")
        if ti is None:
            t = Decimal(len(times))
        else:
            try:
                t = _time(cells[ti].strip(), time_unit)
            except ValueError:
                what = "an ISO-8601 time" if time_unit == "iso8601" else f"a time in {time_unit}"
                raise ConfigError(source, f"line {n}", f"expected {what} in column {time_column!r}, got {cells[ti]!r}") from None
        if times and t <= times[-1]:
            raise ConfigError(source, f"line {n}", f"time {cells[ti] if ti is not None else t!r} does not increase")
        v, gone = sample_value(
            cells[vi].strip(), VALUE_UNITS[value_unit], source, n, where=f" in column {value_column!r}", missing=_MISSING
        )
        times.append(t)
        values.append(v)
        lost.append(gone)
    if all(lost):
        raise ConfigError(source, "", "holds no usable samples")
    t0 = times[0]
    return np.array([float(t - t0) for t in times]), np.array(values), np.array(lost, dtype=bool)


def read_ping(source: str, lines: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RTTs of a ``ping -D`` log at their send times, lost sequence numbers marked (see the module docstring)."""
    replies: dict[int, tuple[Decimal, float]] = {}  # seq → (send time, rtt), first reply only
    seen: set[int] = set()
    last_raw, offset = -1, 0
    for raw in lines:
        m = _PING_LINE.match(raw.strip())
        seq_m = _SEQ.search(raw) if m else None
        if m is None or seq_m is None:
            continue  # the PING header, statistics, blank lines
        raw_seq = int(seq_m["seq"])
        if last_raw >= 0 and raw_seq < last_raw - 32768:  # icmp_seq wrapped at 65536
            offset += 65536
        last_raw = raw_seq
        seq = raw_seq + offset
        seen.add(seq)
        rtt_m = _RTT.search(m["rest"])
        if rtt_m is None or "DUP!" in raw or seq in replies:
            continue  # no answer, an error report, or a duplicate
        rtt = Decimal(rtt_m["rtt"]) * _EXACT_UNITS[rtt_m["unit"] or "ms"]
        replies[seq] = (Decimal(m["ts"]) - rtt, float(rtt))
    if not replies:
        raise ConfigError(
            source,
            "",
            "a ping log with no replies (need lines like '[1700000000.1] 64 bytes from …: icmp_seq=1 ttl=57 time=12.3 ms')",
        )
    answered = sorted(replies)
    t0 = min(replies[s][0] for s in answered)
    seqs = np.arange(min(min(seen), answered[0]), max(max(seen), answered[-1]) + 1)
    sent = np.interp(seqs, answered, [float(replies[s][0] - t0) for s in answered])
    if len(answered) == 1:
        sent = sent + (seqs - answered[0]) * 1.0  # one reply: no spacing to learn, assume ping's default 1 s
    values = np.array([replies[s][1] if s in replies else math.nan for s in seqs])
    lost = np.array([s not in replies for s in seqs], dtype=bool)
    order = np.argsort(sent, kind="stable")
    times = sent[order] - sent[order][0]
    keep = np.concatenate([[True], np.diff(times) > 0])  # replies out of order by more than their spacing: keep the first
    return times[keep], values[order][keep], lost[order][keep]


def add_gaps(
    times: np.ndarray, values: np.ndarray, lost: np.ndarray, max_gap_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mark every silence longer than ``max_gap_s`` as lost: a lost sample one typical spacing after its start."""
    if max_gap_s <= 0 or len(times) < 2:
        return times, values, lost
    dt = np.diff(times)
    step = float(np.median(dt))
    gaps = np.flatnonzero(dt > max_gap_s)
    if not gaps.size:
        return times, values, lost
    at = times[gaps] + np.minimum(step, dt[gaps] / 2)
    idx = gaps + 1
    return np.insert(times, idx, at), np.insert(values, idx, math.nan), np.insert(lost, idx, True)
