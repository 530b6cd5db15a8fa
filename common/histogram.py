"""A log-linear histogram of nanosecond values: percentiles of hours of packets in fixed memory.

Values below 1024 ns are counted exactly; above, each power of two is split into 512 bins, so a
percentile is within 0.1 % of the true value (±25 µs at 50 ms) and the maximum is exact. Adding
a value is a few hundred ns (cheap enough for the release thread); a report is one numpy
cumulative sum over the bins up to the maximum (a few thousand: µs), so it never holds the GIL
for long.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Histogram"]

_BITS = 10  # 2**10 exact values, then 2**9 bins per octave
_SIZE = (64 - _BITS + 2) << (_BITS - 1)  # enough for any 64-bit value


def _index(v: int) -> int:
    if v < (1 << _BITS):
        return v
    shift = v.bit_length() - _BITS
    return (shift << (_BITS - 1)) + (v >> shift)


def _middle(i: int) -> float:
    """The centre of bin ``i`` (exact below 1024)."""
    if i < (1 << _BITS):
        return float(i)
    shift = (i >> (_BITS - 1)) - 1
    low = (i - (shift << (_BITS - 1))) << shift
    return low + ((1 << shift) - 1) / 2


class Histogram:
    """Counts of non-negative integers below 2**63 (negatives count as 0). One writer at a time."""

    __slots__ = ("count", "counts", "max")

    def __init__(self) -> None:
        self.counts = np.zeros(_SIZE, dtype=np.int64)
        self.count = 0
        self.max = 0

    def add(self, v: int) -> None:
        if v < 0:
            v = 0
        self.counts[_index(v)] += 1
        self.count += 1
        if v > self.max:
            self.max = v

    def percentiles(self, qs: tuple[float, ...]) -> list[float]:
        """The values below which shares ``qs`` (0–100) of the counts lie; nan when empty."""
        cumulative = np.cumsum(self.counts[: _index(self.max) + 1])  # the bins in use only
        total = int(cumulative[-1])  # not self.count: the writer may be between two updates
        if not total:
            return [math.nan] * len(qs)
        out = []
        for q in qs:
            rank = min(total, max(1, round(q / 100 * total)))
            out.append(min(_middle(int(np.searchsorted(cumulative, rank))), float(self.max)))
        return out

    def summary(self, scale: float) -> dict[str, float]:
        """p50, p99, p99.9 and max, each multiplied by ``scale`` (e.g. 1e-3 for µs from ns)."""
        p50, p99, p999 = self.percentiles((50, 99, 99.9))
        return {
            "p50": p50 * scale,
            "p99": p99 * scale,
            "p999": p999 * scale,
            "max": (self.max if self.count else math.nan) * scale,
        }
