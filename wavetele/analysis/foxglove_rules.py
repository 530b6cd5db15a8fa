"""The subset of JSON Schema that Foxglove's JSON decoder accepts, as a checker of our own.

Foxglove (Studio, and its open-source fork Lichtblick) turns a ``jsonschema`` channel schema
into message definitions with ``parseJsonSchema`` in ``packages/mcap-support/src/parseJsonSchema.ts``
(repositories ``foxglove/studio`` and ``lichtblick-suite/lichtblick``); a schema it cannot
turn into definitions makes it throw and the channel is unusable. Python's ``jsonschema``
accepts the whole standard, so it cannot tell. The rules below are read from that source
(the code is not copied, only what it accepts):

* every object schema (the root, an object property, an object array item) has
  ``"type": "object"`` and a ``properties`` map (it iterates ``Object.entries(properties)``);
* a property with ``oneOf`` is an enum: every alternative has a numeric ``const``;
* otherwise its ``type`` is one string of ``boolean``, ``string``, ``number``, ``integer``,
  ``object``, ``array``: no type unions (``["number", "null"]``), no ``"null"``, no missing type;
* a string's ``contentEncoding`` is absent or ``base64``;
* an array has an ``items`` schema whose type is ``boolean``, ``string`` (no contentEncoding),
  ``number``, ``integer`` or ``object``: no arrays of arrays, no tuple ``items`` lists.

Beyond the parser: JavaScript numbers hold integers exactly only up to 2^53, so a nanosecond
wall-clock time loses precision in the viewer (see :data:`JS_SAFE_INTEGER`).
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["JS_SAFE_INTEGER", "foxglove_schema_errors"]

JS_SAFE_INTEGER = 2**53 - 1
_SCALARS = ("boolean", "string", "number", "integer")


def foxglove_schema_errors(schema: object, name: str = "") -> list[str]:
    """Every reason Foxglove's ``parseJsonSchema`` would reject ``schema`` (empty: it is accepted)."""
    errors: list[str] = []
    _object(schema, name or "(root)", errors)
    return errors


def _object(schema: object, where: str, errors: list[str]) -> None:
    if not isinstance(schema, Mapping):
        errors.append(f"{where}: a schema must be an object, got {schema!r}")
        return
    if schema.get("type") != "object":
        errors.append(f'{where}: expected "type": "object", got {schema.get("type")!r}')
        return
    props = schema.get("properties")
    if not isinstance(props, Mapping):
        errors.append(f"{where}: an object schema needs a 'properties' map")
        return
    for key, prop in props.items():
        _property(prop, f"{where}.{key}", errors)


def _property(prop: object, where: str, errors: list[str]) -> None:
    if not isinstance(prop, Mapping):
        errors.append(f"{where}: a property schema must be an object, got {prop!r}")
        return
    one_of = prop.get("oneOf")
    if isinstance(one_of, list):
        if not all(isinstance(alt, Mapping) and _is_number(alt.get("const")) for alt in one_of):
            errors.append(f"{where}: oneOf alternatives must all have number consts (an enum)")
        return
    kind = prop.get("type")
    if kind == "object":
        _object(prop, where, errors)
    elif kind == "array":
        _items(prop.get("items"), where, errors)
    elif kind == "string":
        if prop.get("contentEncoding") not in (None, "base64"):
            errors.append(f"{where}: unsupported contentEncoding {prop.get('contentEncoding')!r}")
    elif kind not in _SCALARS:
        errors.append(f"{where}: unsupported type {kind!r} (one of {', '.join((*_SCALARS, 'object', 'array'))}; no unions)")


def _items(items: object, where: str, errors: list[str]) -> None:
    if not isinstance(items, Mapping):
        errors.append(f"{where}: an array needs one 'items' schema, got {items!r}")
        return
    kind = items.get("type")
    if kind == "object":
        _object(items, f"{where}[]", errors)
    elif kind == "string" and items.get("contentEncoding") is not None:
        errors.append(f"{where}[]: array items cannot have a contentEncoding")
    elif kind not in _SCALARS:
        errors.append(f"{where}[]: unsupported array item type {kind!r} (no unions, no arrays of arrays)")


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)
