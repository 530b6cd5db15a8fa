"""Typed configuration: frozen dataclasses loaded from TOML tables with strict validation.

Every field carries its documentation, unit and allowed range in its metadata, so one
definition gives the loader, the error messages and the reference table in README.
Variants (e.g. delay profiles) are unions of dataclasses told apart by their ``kind`` key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

T = TypeVar("T")

__all__ = [
    "ConfigError",
    "ConfigErrors",
    "did_you_mean",
    "load",
    "load_toml",
    "param",
    "read_toml",
    "reference_rows",
    "replace_path",
    "set_dotted",
    "to_dict",
]


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range (``line``: where in the file, if known)."""

    def __init__(self, source: str, where: str, message: str, line: int | None = None):
        self.source = source
        self.where = where
        self.message = message
        self.line = line
        at = f"{source}:{line}" if line else source
        super().__init__(f"{at}: {where}: {message}" if where else f"{at}: {message}")

    def at_line(self, line: int | None) -> ConfigError:
        """The same error placed at ``line`` of its file."""
        return ConfigError(self.source, self.where, self.message, line)


class ConfigErrors(ConfigError):
    """Every error found in one pass over a configuration (a single one reads as that error)."""

    def __init__(self, errors: list[ConfigError]):
        self.errors = errors
        first = errors[0]
        super().__init__(first.source, first.where, first.message, first.line)
        if len(errors) > 1:
            self.args = (f"{len(errors)} errors in {first.source}:\n" + "\n".join(f"  {e}" for e in errors),)


def did_you_mean(word: object, choices: Iterable[object]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` (strings compared), else ``""``."""
    names = [str(c) for c in choices]
    near = difflib.get_close_matches(str(word), names, n=1, cutoff=0.6)
    return f"; did you mean {near[0]!r}?" if near else ""


_INVALID = object()  # a value whose errors were collected


def param(
    default: Any = dataclasses.MISSING,
    doc: str = "",
    *,
    unit: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with its documentation, unit and numeric bounds."""
    meta = {"doc": doc, "unit": unit, "gt": gt, "ge": ge, "lt": lt, "le": le}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file; a missing, unreadable or invalid file is a :class:`ConfigError`."""
    source = str(path)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(source, "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(source, "", "is a directory, not a TOML file") from None
    except PermissionError:
        raise ConfigError(source, "", "not readable (permission denied)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "", f"not UTF-8 text: {exc}") from None


def load_toml(cls: type[T], path: str | Path, table: str | None = None) -> T:
    """Load ``cls`` from a TOML file (optionally from one of its tables)."""
    data = read_toml(path)
    if table is not None:
        data = data.get(table, {})
    return load(cls, data, source=str(path), prefix=table or "")


def load(cls: type[T], data: Mapping[str, Any], *, source: str = "<config>", prefix: str = "") -> T:
    """Build ``cls`` from a mapping, naming the key, the value and what is allowed on error.

    Every error is found in one pass: a :class:`ConfigErrors` lists them all (cross-field
    checks of a table run only once its own keys are valid).
    """
    errors: list[ConfigError] = []
    out = _load_dataclass(cls, data, source, prefix, errors)
    if errors:
        raise ConfigErrors(errors)
    return out


def _where(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _load_dataclass(cls: Any, data: Any, source: str, prefix: str, errors: list[ConfigError] | None = None) -> Any:
    if errors is None:  # a caller outside a pass (tests, unions): fail at the first error
        found: list[ConfigError] = []
        out = _load_dataclass(cls, data, source, prefix, found)
        if found:
            raise ConfigErrors(found)
        return out
    if not isinstance(data, Mapping):
        errors.append(ConfigError(source, prefix or "(top level)", f"expected a table, got {data!r}"))
        return _INVALID
    before = len(errors)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    allowed = ", ".join(sorted(fields))
    for key in sorted(set(data) - set(fields), key=str):
        hint = did_you_mean(key, fields)
        shown = repr(data[key])
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        errors.append(ConfigError(source, _where(prefix, key), f"unknown key (= {shown}); allowed keys here: {allowed}{hint}"))
    values: dict[str, Any] = {}
    for name, f in fields.items():
        where = _where(prefix, name)
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                errors.append(ConfigError(source, where, "required key is missing"))
            continue
        n = len(errors)
        value = _convert(hints[name], data[name], source, where, errors)
        if len(errors) == n and value is not _INVALID:
            try:
                _check_bounds(f, value, source, where)
            except ConfigError as exc:
                errors.append(exc)
                continue
            values[name] = value
    if len(errors) > before:
        return _INVALID
    try:
        return cls(**values)
    except ConfigError as exc:
        errors.append(exc)
    except ValueError as exc:  # cross-field checks in __post_init__
        errors.append(ConfigError(source, prefix or "(top level)", str(exc)))
    return _INVALID


def _check_bounds(f: dataclasses.Field, value: Any, source: str, where: str) -> None:
    meta = f.metadata
    numbers = _numbers(value)
    for x in numbers:
        for bound, ok, text in (
            ("gt", lambda a, b: a > b, ">"),
            ("ge", lambda a, b: a >= b, ">="),
            ("lt", lambda a, b: a < b, "<"),
            ("le", lambda a, b: a <= b, "<="),
        ):
            limit = meta.get(bound)
            if limit is not None and not ok(x, limit):
                raise ConfigError(source, where, f"{value!r} is out of range: must be {text} {limit}")


def _numbers(value: Any) -> list[float]:
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        return [value]
    if isinstance(value, tuple | list):
        return [x for v in value for x in _numbers(v)]
    return []


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (types.UnionType, typing.Union):
        args = get_args(tp)
        text = " or ".join(_type_name(a) for a in args if a is not type(None))
        return f"{text} (optional)" if type(None) in args else text
    if origin in (tuple, list):
        args = get_args(tp)
        inner = _type_name(args[0]) if args else "value"
        return f"list of {inner}"
    if dataclasses.is_dataclass(tp):
        kind = _kind_of(tp)
        return f"table (kind = {kind!r})" if kind else "table"
    return getattr(tp, "__name__", str(tp))


def _kind_of(cls: Any) -> str | None:
    hints = typing.get_type_hints(cls)
    tp = hints.get("kind")
    if tp is not None and get_origin(tp) is Literal:
        return get_args(tp)[0]
    return None


def _convert(tp: Any, value: Any, source: str, where: str, errors: list[ConfigError] | None = None) -> Any:
    """``value`` as ``tp``; an error goes to ``errors`` (the result is then :data:`_INVALID`), or is raised without it."""
    if errors is None:
        found: list[ConfigError] = []
        out = _convert(tp, value, source, where, found)
        if found:
            raise ConfigErrors(found)
        return out
    try:
        return _convert_one(tp, value, source, where, errors)
    except ConfigError as exc:
        errors.append(exc)
        return _INVALID


def _convert_one(tp: Any, value: Any, source: str, where: str, errors: list[ConfigError]) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            choices = ", ".join(repr(a) for a in allowed)
            raise ConfigError(source, where, f"{value!r} is not allowed; choose one of {choices}{did_you_mean(value, allowed)}")
        return value
    if origin in (types.UnionType, typing.Union):
        return _convert_union(tp, value, source, where, errors)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(source, where, f"expected {_type_name(tp)}, got {value!r}")
        inner = get_args(tp)[0]
        items = tuple(_convert(inner, v, source, f"{where}[{i}]", errors) for i, v in enumerate(value))
        return _INVALID if any(v is _INVALID for v in items) else items
    if dataclasses.is_dataclass(tp):
        return _load_dataclass(tp, value, source, where, errors)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, where, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, where, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, where, f"expected a number, got {value!r}")
        try:
            out = float(value)
        except OverflowError:
            raise ConfigError(source, where, f"{value!r} is too large for a number") from None
        if not math.isfinite(out):
            raise ConfigError(source, where, f"expected a finite number, got {value!r}")
        return out
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, where, f"expected a string, got {value!r}")
        return value
    raise TypeError(f"config type {tp!r} at {where} is not supported")


def _convert_union(tp: Any, value: Any, source: str, where: str, errors: list[ConfigError]) -> Any:
    args = [a for a in get_args(tp) if a is not type(None)]
    if value is None and type(None) in get_args(tp):
        return None
    variants = [a for a in args if dataclasses.is_dataclass(a)]
    if variants and isinstance(value, Mapping):
        by_kind = {_kind_of(v): v for v in variants}
        kind = value.get("kind")
        if kind not in by_kind:
            choices = ", ".join(repr(k) for k in by_kind)
            hint = did_you_mean(kind, by_kind) if kind is not None else ""
            raise ConfigError(source, f"{where}.kind", f"{kind!r} is not allowed; choose one of {choices}{hint}")
        return _load_dataclass(by_kind[kind], value, source, where, errors)
    for a in args:
        try:
            return _convert(a, value, source, where)
        except ConfigError:
            continue
    raise ConfigError(source, where, f"expected {_type_name(tp)}, got {value!r}")


def to_dict(obj: Any) -> Any:
    """A plain (TOML/JSON-ready) form of a config dataclass, ``None`` fields left out."""
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            v = getattr(obj, f.name)
            if v is not None:
                out[f.name] = to_dict(v)
        return out
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def parse_assignment(item: str, source: str = "--set") -> tuple[str, Any]:
    """``key.path=value`` with the value parsed as TOML (a bare word is a string)."""
    if "=" not in item:
        raise ConfigError(source, item, "expected KEY=VALUE, e.g. control.sigma=-3")
    key, text = item.split("=", 1)
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    return key.strip(), value


def replace_path(obj: T, dotted: str, value: Any, *, source: str = "<override>") -> T:
    """A copy of ``obj`` with ``a.b.c = value`` applied and validated (for overrides and sweeps)."""
    data = to_dict(obj)
    set_dotted(data, dotted, value, source=source)
    return load(type(obj), data, source=source)


def set_dotted(data: dict, dotted: str, value: Any, *, source: str = "<override>") -> None:
    """``data[a][b][c] = value`` for ``a.b.c``, making missing tables; a non-table on the way is a ConfigError."""
    node = data
    keys = dotted.split(".")
    for key in keys[:-1]:
        node = node.setdefault(key, {})
        if not isinstance(node, dict):
            raise ConfigError(source, dotted, f"{key} is not a table")
    node[keys[-1]] = value


def reference_rows(cls: Any, prefix: str = "") -> list[tuple[str, str, str, str, str]]:
    """Rows ``(key, type, unit, default, doc)`` documenting every field, nested tables included."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key = _where(prefix, f.name)
        tp = hints[f.name]
        nested = _nested_dataclasses(tp)
        if nested and f.name != "kind":
            rows.append((f"[{key}]", _type_name(tp), "", "", f.metadata.get("doc", "")))
            for sub in nested:
                kind = _kind_of(sub)
                sub_prefix = f"{key}" if kind is None else f"{key}(kind={kind})"
                rows.extend(reference_rows(sub, sub_prefix))
            continue
        if f.default is not dataclasses.MISSING:
            default = repr(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = repr(to_dict(f.default_factory()))
        else:
            default = "required"
        bounds = _bounds_text(f.metadata)
        doc = f.metadata.get("doc", "")
        rows.append((key, _type_name(tp) + bounds, f.metadata.get("unit", ""), default, doc))
    return rows


def _nested_dataclasses(tp: Any) -> list[Any]:
    if dataclasses.is_dataclass(tp):
        return [tp]
    origin = get_origin(tp)
    if origin in (types.UnionType, typing.Union, tuple):
        return [a for a in get_args(tp) if dataclasses.is_dataclass(a)]
    return []


def _bounds_text(meta: Mapping[str, Any]) -> str:
    parts = [f"{sym} {meta[k]}" for k, sym in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")) if meta.get(k) is not None]
    return f" ({', '.join(parts)})" if parts else ""
