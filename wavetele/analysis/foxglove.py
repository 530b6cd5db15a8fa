"""JSON Schemas for the recorded message types, and their JSON form, for Foxglove.

Foxglove decodes ``json`` channels with ``jsonschema`` schemas, not msgpack, so the export
turns every payload into a JSON object described here. What changes on the way:

* wave packets use the WavePacket names (``send_ns``, ``incarnation``…) instead of the wire's
  short keys, and ``w`` / ``W`` are arrays (one number per DOF);
* telemetry fields ``x.0``, ``x.1``… of an n-DOF run become one array ``x`` (so a Plot path
  reads ``.x[0]``; the dot would otherwise mean a nested field);
* truth records gain ``applied_delay_s = (release_ns − arrival_ns)/1e9`` (null if not delivered);
* NaN and ±inf become null (JSON has neither).

Nanosecond times stay integers: exact in the file, but JavaScript numbers keep only about
0.25 µs of them, which Foxglove's plots do not notice.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from wavetele.common.packets import WavePacket
from wavetele.recording.layout import ALIVE_SCHEMA

__all__ = [
    "KIND_SCHEMAS",
    "SCHEMA_DIALECT",
    "WAVE_SCHEMA",
    "json_value",
    "schema_for",
    "state_schema",
]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_NUMBER = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_INT_OR_NULL = {"type": ["integer", "null"]}
_VECTOR = {"type": "array", "items": {"type": "number"}}

WAVE_SCHEMA = {
    "$schema": SCHEMA_DIALECT,
    "title": "wavetele.WavePacket",
    "description": "One tick of one direction: the wave (or power variable) w, its integral W = Σ w·dt, the sender's energies.",
    "type": "object",
    "properties": {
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
    "required": ["session", "direction", "incarnation", "seq", "tick", "send_ns", "w", "W", "e_wave", "e_in", "e_out", "flags"],
    "additionalProperties": False,
}

TRUTH_SCHEMA = {
    "$schema": SCHEMA_DIALECT,
    "title": "wavetele.NetemTruth",
    "description": "What netem did with one copy of one packet.",
    "type": "object",
    "properties": {
        "key": {"type": "string", "description": "the key the packet arrived on"},
        "dir": {"type": ["string", "integer"], "description": "forward (master → slave) or backward"},
        "seq": _INT,
        "n": _INT,
        "copy": _INT,
        "size": _INT,
        "arrival_ns": _INT,
        "planned_delay_s": _NUMBER,
        "due_ns": _INT_OR_NULL,
        "release_ns": _INT_OR_NULL,
        "lateness_ns": _INT_OR_NULL,
        "fate": {"type": "string"},
        "applied_delay_s": {**_NUMBER, "description": "release − arrival (s); null if not delivered"},
    },
    "required": ["seq", "fate", "arrival_ns"],
    "additionalProperties": True,
}

META_SCHEMA = {
    "$schema": SCHEMA_DIALECT,
    "title": "wavetele.Meta",
    "description": "A process's session parameters, published once a second.",
    "type": "object",
    "properties": {
        "role": {"type": "string"},
        "session": {"type": "string"},
        "host": {"type": "string"},
        "pid": _INT,
        "version": {"type": "string"},
        "start_ns": _INT,
        "clock_offset_ns": _INT_OR_NULL,
        "scenario_toml": {"type": "string"},
    },
    "required": ["role"],
    "additionalProperties": True,
}

OBJECT_SCHEMA = {
    "$schema": SCHEMA_DIALECT,
    "title": "wavetele.Object",
    "description": "Any other map (e.g. netem/state), as published.",
    "type": "object",
}

KIND_SCHEMAS = {
    "wave": WAVE_SCHEMA,
    "truth": TRUTH_SCHEMA,
    "meta": META_SCHEMA,
    "alive": {**ALIVE_SCHEMA, "$schema": SCHEMA_DIALECT},
    "netem-state": OBJECT_SCHEMA,
    "other": OBJECT_SCHEMA,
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
            props[name] = {"type": "array", "items": _NUMBER, "minItems": n, "maxItems": n}
        elif name in ("tick", "t_ns"):
            props[name] = _INT
        elif isinstance(value, str):
            props[name] = {"type": "string"}
        else:
            props[name] = _NUMBER
    return {
        "$schema": SCHEMA_DIALECT,
        "title": title,
        "description": "A station's state at one tick (fields of common.station plus loop statistics).",
        "type": "object",
        "properties": props,
        "required": [n for n in ("tick", "t_ns") if n in props],
        "additionalProperties": True,
    }


def schema_for(kind: str, example: object, role: str = "") -> dict:
    """The schema of a channel of this kind (a state schema is built from an example message of that role)."""
    if kind == "state" and isinstance(example, dict):
        return state_schema(example, f"wavetele.State.{role}" if role else "wavetele.State")
    return KIND_SCHEMAS[kind]


def _clean(v: object) -> object:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, bytes):
        return v.hex()
    return v


def json_value(kind: str, value: object) -> object:
    """The JSON form of a decoded payload (see the module docstring)."""
    if isinstance(value, WavePacket):
        w, big_w = value.w, value.W
        return _clean(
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
        return _clean(out)
    if kind == "truth" and isinstance(value, dict):
        a, r = value.get("arrival_ns"), value.get("release_ns")
        applied = (r - a) / 1e9 if isinstance(a, int) and isinstance(r, int) else None
        return _clean({**value, "applied_delay_s": applied})
    return _clean(value)
