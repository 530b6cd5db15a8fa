"""From a recording to the series ``wavetele sim`` produces: one time axis, every station field, true delays.

* Time axis: the master's telemetry ticks, ``master.t = (t_ns − first t_ns)/1e9``.
* Slave fields are put on that axis at the master's times (slave clock moved to the master's
  by the median of its ``clock_offset_ns`` estimates): linear interpolation for real-valued
  fields, the latest value (zero-order hold) for integer ones such as ``rx_seq`` and ``flags``.
* ``net.fwd_delay`` / ``net.bwd_delay``: the true delay of the packet the receiver holds
  (its ``rx_seq``): from netem's truth the applied delay ``release_ns − arrival_ns``; with no
  truth, recv minus sent log time of that seq (both the recorder's clock); with neither key,
  the receiver's own timestamp transit ``tau_ts``. 0 before the first packet, as in ``sim``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from wavetele.common.keys import DIRECTIONS as ALL_DIRECTIONS
from wavetele.common.keys import direction_of
from wavetele.recording.mcap_file import RecordingError

if TYPE_CHECKING:
    from wavetele.recording.reader import Recording

__all__ = ["DIRECTIONS", "build_series", "clock_shift_ns", "observed_delays", "station_table", "truth_table"]

DIRECTIONS = {d.key: d.link for d in ALL_DIRECTIONS}
_NOT_SERIES = ("t_ns",)  # too large for float64 without losing precision; ``t`` carries the time


def station_table(rec: Recording, role: str) -> dict[str, np.ndarray]:
    """One role's telemetry as columns (numeric fields of the first map), in time order, duplicates removed."""
    key = f"state/{role}"
    if not any(c.key == key for c in rec.channels.values()):
        raise RecordingError(rec.path, f"no {key} telemetry in this recording: a series needs both stations' state")
    rows = rec.maps(key)
    rows = [r for r in rows if isinstance(r.get("t_ns"), int)]
    if not rows:
        raise RecordingError(rec.path, f"{key} has no telemetry map with t_ns")
    rows.sort(key=lambda r: (r["t_ns"], r.get("tick", 0)))
    keep = [
        r for i, r in enumerate(rows) if i == 0 or (r["t_ns"], r.get("tick")) != (rows[i - 1]["t_ns"], rows[i - 1].get("tick"))
    ]
    first = keep[0]
    names = [k for k, v in first.items() if isinstance(v, int | float) and not isinstance(v, bool)]
    out: dict[str, np.ndarray] = {}
    for name in names:
        col = [r.get(name) for r in keep]
        if all(isinstance(v, int) and not isinstance(v, bool) for v in col):
            out[name] = np.array(col, dtype=np.int64)
        else:
            out[name] = np.array([math.nan if v is None else v for v in col], dtype=float)
    return out


def clock_shift_ns(slave: dict[str, np.ndarray]) -> int:
    """Master clock − slave clock: the median of the slave's nonzero ``clock_offset_ns`` estimates (0 if none)."""
    offsets = slave.get("clock_offset_ns")
    if offsets is None or not np.any(offsets != 0):
        return 0
    return int(np.median(offsets[offsets != 0]))


def _on_axis(t_src: np.ndarray, values: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    if values.dtype.kind == "i":
        i = np.searchsorted(t_src, t_dst, side="right") - 1
        return values[np.clip(i, 0, len(values) - 1)].astype(float)
    return np.interp(t_dst, t_src, values)


def _direction(row: dict) -> str | None:
    try:
        d = direction_of(row.get("dir")).key
    except (KeyError, TypeError):
        d = None
    if d is None and isinstance(row.get("key"), str):
        d = next((x for x in DIRECTIONS if f"/{x}/" in row["key"]), None)
    return d


def truth_table(rec: Recording) -> dict[str, dict[str, np.ndarray]]:
    """netem's per-copy fates by direction (``m2s``/``s2m``): seq, copy, fate, arrival/due/release ns, planned delay."""
    if not any(c.key == "netem/truth" for c in rec.channels.values()):
        return {}
    rows = rec.maps("netem/truth")
    by_dir: dict[str, list[dict]] = {"m2s": [], "s2m": []}
    for r in rows:
        d = _direction(r)
        if d is not None:
            by_dir[d].append(r)

    def ints(rs: list[dict], k: str) -> np.ndarray:
        return np.array([r[k] if isinstance(r.get(k), int) else -1 for r in rs], dtype=np.int64)

    def floats(rs: list[dict], k: str) -> np.ndarray:
        return np.array([r[k] if isinstance(r.get(k), float | int) else math.nan for r in rs], dtype=float)

    out = {}
    for d, rs in by_dir.items():
        if rs:
            out[d] = {
                "seq": ints(rs, "seq"),
                "copy": ints(rs, "copy"),
                "fate": np.array([str(r.get("fate", "")) for r in rs]),
                "arrival_ns": ints(rs, "arrival_ns"),
                "due_ns": ints(rs, "due_ns"),
                "release_ns": ints(rs, "release_ns"),
                "planned_delay_s": floats(rs, "planned_delay_s"),
            }
    return out


def observed_delays(rec: Recording, direction: str) -> dict[str, np.ndarray] | None:
    """Sent vs recv of one direction matched on seq, by the recorder's receive times (one clock)."""
    sent_key, recv_key = f"{direction}/sent", f"{direction}/recv"
    keys = {c.key for c in rec.channels.values()}
    if sent_key not in keys or recv_key not in keys:
        return None
    # seq and log time from the same (valid) messages: a hostile payload on the key is simply skipped
    sent, recv = rec.table(sent_key, ("seq", "log_ns")), rec.table(recv_key, ("seq", "log_ns"))
    return {"sent_seq": sent["seq"], "sent_ns": sent["log_ns"], "recv_seq": recv["seq"], "recv_ns": recv["log_ns"]}


def _delay_by_seq(rec: Recording, truth: dict, direction: str) -> dict[int, float]:
    t = truth.get(direction)
    if t is not None:
        ok = (t["fate"] == "delivered") & (t["release_ns"] >= 0) & (t["arrival_ns"] >= 0)
        out: dict[int, float] = {}
        # the first copy released carries the delay a receiver sees first; later copies are duplicates
        order = np.argsort(t["release_ns"][ok], kind="stable")
        for s, a, r in zip(t["seq"][ok][order], t["arrival_ns"][ok][order], t["release_ns"][ok][order], strict=True):
            out.setdefault(int(s), (int(r) - int(a)) / 1e9)
        return out
    obs = observed_delays(rec, direction)
    if obs is None:
        return {}
    sent = dict(zip(obs["sent_seq"].tolist(), obs["sent_ns"].tolist(), strict=True))
    out = {}
    for s, r in zip(obs["recv_seq"].tolist(), obs["recv_ns"].tolist(), strict=True):
        if s in sent and s not in out:
            out[s] = (r - sent[s]) / 1e9
    return out


def _held_delay(rx_seq: np.ndarray, by_seq: dict[int, float], fallback: np.ndarray) -> np.ndarray:
    """Delay of the held packet per tick; 0 before the first, the receiver's own ``tau_ts`` when unknown."""
    if not by_seq:
        return np.where(rx_seq < 0, 0.0, fallback)
    out = np.array([by_seq.get(int(s), math.nan) for s in rx_seq], dtype=float)
    out[rx_seq < 0] = 0.0
    missing = np.isnan(out)
    out[missing] = fallback[missing]
    return out


def build_series(rec: Recording) -> dict[str, np.ndarray]:
    """See the module docstring."""
    m = station_table(rec, "master")
    s = station_table(rec, "slave")
    t0 = int(m["t_ns"][0])
    axis_ns = m["t_ns"] - t0
    ts_ns = s["t_ns"] + clock_shift_ns(s) - t0
    series: dict[str, np.ndarray] = {}
    for name, col in m.items():
        if name not in _NOT_SERIES:
            series[f"master.{name}"] = col.astype(float)
    series["master.t"] = axis_ns / 1e9
    for name, col in s.items():
        if name not in _NOT_SERIES:
            series[f"slave.{name}"] = _on_axis(ts_ns, col, axis_ns)
    series["slave.t"] = series["master.t"]
    truth = truth_table(rec)
    for direction, receiver, out in (("m2s", "slave", "net.fwd_delay"), ("s2m", "master", "net.bwd_delay")):
        rx = series.get(f"{receiver}.rx_seq")
        tau_ts = series.get(f"{receiver}.tau_ts", np.zeros_like(series["master.t"]))
        if rx is None:
            series[out] = tau_ts.copy()
            continue
        series[out] = _held_delay(rx.astype(np.int64), _delay_by_seq(rec, truth, direction), tau_ts)
    return series
