"""Where each key of a TOML file is, by line: ``tomllib`` gives values, not positions, and an
error a person can act on names the line (``scenario.toml:12: control.mode: …``).

A line scanner, not a parser: it follows ``[table]`` and ``[[array]]`` headers and
``key = value`` lines (dotted and quoted keys included) and is used only after ``tomllib`` has
accepted the file. Keys inside inline tables and multi-line arrays take the line of the key
that holds them.
"""

from __future__ import annotations

import re

from wavetele.common.config import ConfigError

__all__ = ["key_lines", "place"]

_HEADER = re.compile(r"^\s*\[\[?\s*(?P<name>[^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*(?P<key>(?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')(?:\s*\.\s*(?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*'))*)\s*=")
_PART = re.compile(r"[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*'")


def _parts(dotted: str) -> list[str]:
    return [p.strip("\"'") for p in _PART.findall(dotted)]


def key_lines(text: str) -> dict[str, int]:
    """Dotted key (``network.forward.delay.kind``) and table name → the 1-based line it is set on."""
    out: dict[str, int] = {}
    table: list[str] = []
    in_string = False
    for n, line in enumerate(text.splitlines(), start=1):
        if line.count('"""') % 2 or line.count("'''") % 2:
            in_string = not in_string
            if not in_string:
                continue
        if in_string:
            continue
        m = _HEADER.match(line)
        if m:
            table = _parts(m["name"])
            out.setdefault(".".join(table), n)
            continue
        m = _KEY.match(line)
        if m:
            out.setdefault(".".join([*table, *_parts(m["key"])]), n)
    return out


def place(error: ConfigError, lines: dict[str, int]) -> ConfigError:
    """``error`` with the line of its key, or of the nearest enclosing table that the file sets."""
    path = re.sub(r"\[\d+\]", "", error.where).split(".")
    while path:
        line = lines.get(".".join(path))
        if line:
            return error.at_line(line)
        path.pop()
    return error
