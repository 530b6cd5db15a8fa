"""The control modes by name, in a module of their own so command lines can offer them without loading a scheme."""

from __future__ import annotations

__all__ = ["MODES"]

MODES: tuple[str, ...] = ("power", "wave", "wave-integral", "wave-integral-id", "lcs", "energy-monitor", "tdpa", "pd-delay")
