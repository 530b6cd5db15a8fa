"""Reading time series from small CSV files with errors that name the file and the line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from wavetele.common.config import ConfigError

__all__ = ["is_number", "read_lines", "read_series", "sample_value"]

_MISSING = ("", "lost", "nan", "-")


def read_lines(path: str | Path, what: str = "file") -> tuple[str, list[str]]:
    """``(source, lines)`` of a UTF-8 text file; a missing or undecodable file is a :class:`ConfigError`."""
    source = str(path)
    try:
        return source, Path(path).read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise ConfigError(source, "", f"{what} not found") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "", f"not UTF-8 text: {exc}") from None


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.replace(";", ",").replace("\t", ",").split(",")]


def is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _is_header(line: str) -> bool:
    """A first line with a word that is neither a number nor a missing mark, e.g. ``time_s,delay_s``."""
    return any(c.lower() not in _MISSING and not is_number(c) for c in _cells(line))


def sample_value(
    text: str, scale: float, source: str, n: int, *, where: str = "", missing: tuple[str, ...] = _MISSING
) -> tuple[float, bool]:
    """``(value·scale, False)`` of one cell, ``(nan, True)`` for a loss mark; ConfigError naming line ``n`` else."""
    if text.lower() in missing:
        return math.nan, True
    try:
        v = float(text) * scale
    except ValueError:
        raise ConfigError(source, f"line {n}", f"expected a number or 'lost'{where}, got {text!r}") from None
    if not math.isfinite(v):
        raise ConfigError(source, f"line {n}", f"expected a finite value, got {text!r}")
    return v, False


def read_series(path: str | Path, *, interval_s: float = 1.0, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times, values, missing)`` from ``time_s,value`` lines or one value per line.

    One-column files are spaced ``interval_s`` apart; values are multiplied by ``scale``.
    Comments start with ``#``; a first line of words is a header; ``lost``, ``nan``, ``-`` or
    an empty value marks a missing sample (its value is NaN). Times must increase.
    """
    source, lines = read_lines(path)
    times: list[float] = []
    values: list[float] = []
    missing: list[bool] = []
    seen_content = False
    for n, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if not seen_content:
            seen_content = True
            if _is_header(line):
                continue
        cells = _cells(line)
        if len(cells) > 2:
            raise ConfigError(source, f"line {n}", f"expected 'time_s,value' or one value, got {raw!r}")
        t_text, v_text = (cells[0], cells[1]) if len(cells) == 2 else (None, cells[0])
        if t_text is None:
            t = len(times) * interval_s
        else:
            try:
                t = float(t_text)
            except ValueError:
                raise ConfigError(source, f"line {n}", f"expected a time in seconds, got {t_text!r}") from None
            if not math.isfinite(t):
                raise ConfigError(source, f"line {n}", f"expected a finite time, got {t_text!r}")
        if times and t <= times[-1]:
            raise ConfigError(source, f"line {n}", f"time {t} does not increase (previous {times[-1]})")
        v, gone = sample_value(v_text, scale, source, n)
        times.append(t)
        values.append(v)
        missing.append(gone)
    if not any(not m for m in missing):
        raise ConfigError(source, "", "holds no usable samples")
    return np.array(times), np.array(values), np.array(missing, dtype=bool)
