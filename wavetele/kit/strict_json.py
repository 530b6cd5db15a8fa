"""Strict JSON for the files runs and processes leave behind (metrics, exit summaries).

Python's ``json`` writes NaN and Infinity, which no strict reader takes (a browser's ``JSON.parse``,
``jq``, most JSON libraries); an empty histogram's percentiles are NaN, so a short run's summary
would be unreadable there. Such values become null.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["dumps", "json_safe"]


def json_safe(obj: Any) -> Any:
    """``obj`` with NaN and ±inf as None and numpy scalars as plain numbers (dicts, lists and tuples walked)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj: Any, indent: int | None = 2) -> str:
    """``obj`` as strict JSON text ending in a newline; raises on what JSON cannot hold (an array, say)."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False) + "\n"
