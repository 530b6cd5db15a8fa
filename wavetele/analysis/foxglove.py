"""JSON Schemas for the recorded message types, and their JSON form, for Foxglove.

Foxglove decodes ``json`` channels with ``jsonschema`` schemas, not msgpack, and accepts only
the subset of JSON Schema its parser understands (``wavetele.analysis.foxglove_rules``: one
type per field, no ``null``, ``properties`` on every object). So the export turns every
payload into a JSON object described here, and what changes on the way is:

* a value that is not finite (NaN, ±inf) or null is left out of its message, and so is an
  array holding one: JSON has no NaN, and Foxglove no nullable types; a Plot shows a gap;
* every integer ``*_ns`` field (wall-clock nanoseconds, above 2^53, so JavaScript keeps them
  only to about 0.25 µs) gets a float companion ``*_s`` in seconds; the integer stays exact;
* wave packets use the WavePacket names (``send_ns``, ``incarnation``…) instead of the wire's
  short keys, and ``w`` / ``W`` are arrays (one number per DOF);
* telemetry fields ``x.0``, ``x.1``… of an n-DOF run become one array ``x`` (a Plot path reads
  ``.x[0]``; the dot would otherwise mean a nested field);
* truth records gain ``applied_delay_s = (release_ns − arrival_ns)/1e9`` (delivered copies only);
* the processes' ``logging`` records (``log/<role>``: ``wavetele.kit.logs``) are written as
  ``foxglove.Log`` (the well-known schema the Log panel reads) on the one log topic
  ``/wavetele/<session>/log`` (``log_from_payload``), and so are liveliness changes;
* a payload that is not a map becomes ``{"value": …}`` (Foxglove needs an object).

State, meta, netem state and other maps get a schema inferred from the channel's first
message; a field the parser cannot type there (null, an empty list, a list of lists) is left
undeclared: still in the message, shown by Raw Messages, but not offered by a Plot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from wavetele.common.packets import WavePacket
from wavetele.recording.layout import ALIVE_SCHEMA

__all__ = [
    "KIND_SCHEMAS",
    "LOG_LEVELS",
    "LOG_SCHEMA",
    "SCHEMA_DIALECT",
    "WAVE_SCHEMA",
    "infer_schema",
    "json_value",
    "log_from_payload",
    "log_level",
    "log_record",
    "schema_for",
    "state_schema",
]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_NUMBER = {"type": "number"}
_INT = {"type": "integer"}
_VECTOR = {"type": "array", "items": _NUMBER}
_GONE = object()  # a value left out of its message


def _seconds_of(ns_name: str) -> tuple[str, dict]:
    name = ns_name[: -len("_ns")] + "_s"
    return name, {"type": "number", "description": f"{ns_name} in seconds (a float: JavaScript keeps ~0.25 µs of it)"}


def _with_seconds(props: dict[str, dict]) -> dict[str, dict]:
    """``props`` with a ``*_s`` companion after every integer ``*_ns`` property."""
    out: dict[str, dict] = {}
    for name, prop in props.items():
        out[name] = prop
        if name.endswith("_ns") and prop.get("type") == "integer":
            s_name, s_prop = _seconds_of(name)
            if s_name not in props:
                out[s_name] = s_prop
    return out


def _object(title: str, description: str, props: dict[str, dict], required: Iterable[str] = ()) -> dict:
    return {
        "$schema": SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": _with_seconds(props),
        "required": list(required),
    }


WAVE_SCHEMA = {
    **_object(
        "wavetele.WavePacket",
        "One tick of one direction: the wave (or power variable) w, its integral W = Σ w·dt, the sender's energies.",
        {
            "session": {"type": "string"},
            "direction": {"type": "integer", "description": "0 = master → slave, 1 = slave → master"},
            "incarnation": _INT,
            "seq": _INT,
            "tick": _INT,
            "send_ns": {"type": "integer", "description": "sender's wall clock at sending (ns)"},
            "w": {**_VECTOR, "description": "transmitted variable per DOF"},
            "W": {**_VECTOR, "description": "its integral per DOF"},
            "e_wave": {"type": "number", "description": "Σ ½w² dt sent (J)"},
            "e_in": {"type": "number", "description": "energy into the channel at the sender's port (J)"},
            "e_out": {"type": "number", "description": "energy out of the channel at the sender's port (J)"},
            "flags": {"type": "integer", "description": "1 = holding, 2 = fading"},
        },
        ["session", "direction", "incarnation", "seq", "tick", "send_ns", "w", "W", "e_wave", "e_in", "e_out", "flags"],
    ),
    "additionalProperties": False,
}

TRUTH_SCHEMA = _object(
    "wavetele.NetemTruth",
    "What netem did with one copy of one packet (times and delays only where they exist).",
    {
        "key": {"type": "string", "description": "the key the packet arrived on"},
        "dir": {"type": "string", "description": "forward (master → slave) or backward"},
        "seq": _INT,
        "n": _INT,
        "copy": _INT,
        "size": _INT,
        "arrival_ns": _INT,
        "planned_delay_s": {"type": "number", "description": "the model's delay (s); absent if not delivered"},
        "due_ns": _INT,
        "release_ns": _INT,
        "lateness_ns": _INT,
        "fate": {"type": "string", "description": "delivered, loss, blackout, queue, trace-loss, too-large, shutdown"},
        "applied_delay_s": {"type": "number", "description": "release − arrival (s); absent if not delivered"},
    },
    ["seq", "fate", "arrival_ns"],
)

LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LOG_SCHEMA = _object(
    "foxglove.Log",
    "A log message (Foxglove's well-known schema, read by the Log panel).",
    {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
            },
            "description": "Timestamp of log message",
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [{"title": k.upper(), "const": v} for k, v in LOG_LEVELS.items()],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    ["timestamp", "level", "message", "name", "file", "line"],
)

KIND_SCHEMAS = {
    "wave": WAVE_SCHEMA,
    "truth": TRUTH_SCHEMA,
    "alive": {**ALIVE_SCHEMA, "$schema": SCHEMA_DIALECT},
    "log": LOG_SCHEMA,
}
"""The schemas that do not depend on a channel's first message."""


def log_level(levelno: object) -> str:
    """The ``foxglove.Log`` level of a Python ``logging`` level number (``unknown`` if it is not one)."""
    if not isinstance(levelno, int) or isinstance(levelno, bool) or levelno <= 0:
        return "unknown"
    for name, at_least in (("fatal", 50), ("error", 40), ("warning", 30), ("info", 20)):
        if levelno >= at_least:
            return name
    return "debug"


def log_from_payload(value: object, fallback_ns: int) -> dict | None:
    """The ``foxglove.Log`` message of one ``log/<role>`` payload (``wavetele.kit.logs.log_payload``); None if the
    payload is not one. The record's own time when it has one, else ``fallback_ns`` (the receive time)."""
    if not isinstance(value, Mapping) or not isinstance(value.get("msg"), str):
        return None
    t = value.get("t_ns")
    t_ns = t if isinstance(t, int) and not isinstance(t, bool) and t > 0 else fallback_ns
    line = value.get("line")
    return log_record(
        t_ns,
        log_level(value.get("level")),
        value["msg"],
        str(value.get("name", "")),
        str(value.get("file", "")),
        line if isinstance(line, int) and not isinstance(line, bool) and line >= 0 else 0,
    )


def log_record(t_ns: int, level: str, message: str, name: str, file: str = "", line: int = 0) -> dict:
    """One ``foxglove.Log`` message."""
    return {
        "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
        "level": LOG_LEVELS[level],
        "message": message,
        "name": name,
        "file": file,
        "line": line,
    }


def _grouped_fields(names: Iterable[str]) -> dict[str, int | None]:
    """Field name → vector length (``x.0``, ``x.1`` → ``x``: 2), None for scalars; first-seen order."""
    out: dict[str, int | None] = {}
    for name in names:
        base, dot, idx = name.rpartition(".")
        if dot and idx.isdigit():
            out[base] = max(out.get(base) or 0, int(idx) + 1)
        else:
            out[name] = None
    return out


def state_schema(example: dict, title: str = "wavetele.State") -> dict:
    """The schema of one station's telemetry, from one of its maps (fields differ by role, DOF and version)."""
    props: dict[str, dict] = {}
    for name, width in _grouped_fields(example).items():
        value = example.get(name)
        if width is not None or isinstance(value, list):
            n = width if width is not None else len(value)
            props[name] = {**_VECTOR, "minItems": n, "maxItems": n}
        elif name == "tick" or name.endswith("_ns"):
            props[name] = _INT
        elif isinstance(value, str):
            props[name] = {"type": "string"}
        else:
            props[name] = _NUMBER
    schema = _object(
        title,
        "A station's state at one tick (fields of common.station plus loop statistics).",
        props,
        [n for n in ("tick", "t_ns") if n in props],
    )
    return {**schema, "additionalProperties": True}


def _infer(value: object, name: str = "") -> dict | None:
    """The schema of one value as the parser can type it, None if it cannot (null, [], a list of lists)."""
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return _INT if name.endswith("_ns") else _NUMBER
    if isinstance(value, float):
        return _NUMBER
    if isinstance(value, str | bytes):
        return {"type": "string"}
    if isinstance(value, Mapping):
        props = {str(k): s for k, v in value.items() if (s := _infer(v, str(k))) is not None}
        return {"type": "object", "properties": _with_seconds(props)}
    if isinstance(value, list | tuple) and value:
        items = [_infer(v) for v in value]
        if all(s is not None and s == items[0] for s in items) and items[0]["type"] != "array":
            return {"type": "array", "items": items[0]}
    return None


def infer_schema(example: object, title: str, description: str) -> dict:
    """A Foxglove-typable schema of a map from one example (see the module docstring)."""
    inferred = _infer(example if isinstance(example, Mapping) else {"value": example})
    assert inferred is not None
    return {**_object(title, description, inferred["properties"]), "additionalProperties": True}


def schema_for(kind: str, example: object, name: str = "") -> dict:
    """The schema of a channel of this kind; ``name`` (a role, or a key below the session) makes its title unique."""
    suffix = f".{name.replace('/', '.')}" if name else ""
    if kind == "state" and isinstance(example, dict):
        return state_schema(example, f"wavetele.State{suffix}")
    if kind in KIND_SCHEMAS:
        return KIND_SCHEMAS[kind]
    if kind == "meta":
        return infer_schema(example, f"wavetele.Meta{suffix}", "A process's session parameters, published once a second.")
    if kind == "netem-state":
        return infer_schema(example, "wavetele.NetemState", "netem's counters and percentiles, as published.")
    return infer_schema(example, f"wavetele.Other{suffix}", "Any other map, as published.")


def _clean(v: object, name: str = "") -> object:
    """``v`` as Foxglove-typable JSON: non-finite and null values (and arrays holding them) become :data:`_GONE`."""
    if v is None:
        return _GONE
    if isinstance(v, float):
        return v if math.isfinite(v) else _GONE
    if isinstance(v, Mapping):
        out: dict[str, object] = {}
        for k, x in v.items():
            key = str(k)
            c = _clean(x, key)
            if c is _GONE:
                continue
            out[key] = c
            if key.endswith("_ns") and isinstance(c, int) and not isinstance(c, bool):
                s_name = _seconds_of(key)[0]
                if s_name not in v:
                    out[s_name] = c / 1e9
        return out
    if isinstance(v, list | tuple):
        items = [_clean(x) for x in v]
        return _GONE if any(x is _GONE for x in items) else items
    if isinstance(v, bytes):
        return v.hex()
    return v


def _map(value: dict) -> dict:
    out = _clean(value)
    assert isinstance(out, dict)
    return out


def json_value(kind: str, value: object) -> dict:
    """The JSON form of a decoded payload (see the module docstring)."""
    if isinstance(value, WavePacket):
        w, big_w = value.w, value.W
        return _map(
            {
                "session": value.session,
                "direction": value.direction,
                "incarnation": value.incarnation,
                "seq": value.seq,
                "tick": value.tick,
                "send_ns": value.send_ns,
                "w": [w] if isinstance(w, float) else w.tolist(),
                "W": [big_w] if isinstance(big_w, float) else big_w.tolist(),
                "e_wave": value.e_wave,
                "e_in": value.e_in,
                "e_out": value.e_out,
                "flags": value.flags,
            }
        )
    if kind == "state" and isinstance(value, dict):
        out: dict = {}
        for name, width in _grouped_fields(value).items():
            out[name] = [value.get(f"{name}.{i}") for i in range(width)] if width is not None else value[name]
        return _map(out)
    if kind == "truth" and isinstance(value, dict):
        a, r = value.get("arrival_ns"), value.get("release_ns")
        applied = (r - a) / 1e9 if isinstance(a, int) and isinstance(r, int) else None
        d = value.get("dir")
        direction = {0: "forward", 1: "backward"}.get(d, d) if isinstance(d, int) else d
        return _map({**value, "dir": direction, "applied_delay_s": applied})
    return _map(value if isinstance(value, dict) else {"value": value})
