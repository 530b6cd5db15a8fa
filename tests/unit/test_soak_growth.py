"""The soak's memory verdict: swings are not growth, a steady leak is."""

from __future__ import annotations

import math

import pytest

from wavetele.bench.soak import _growth

_MIB = 1024  # samples are in KiB


def _series(minutes: float, mib_at) -> list[tuple[float, int]]:
    return [(t, round(mib_at(t) * _MIB)) for t in range(0, round(minutes * 60) + 1, 5)]


def test_a_swing_that_ends_high_is_not_growth() -> None:
    """100 MiB ± 7 with a 40 s period: the last samples sit on a crest, the verdict stays near zero."""
    samples = _series(10, lambda t: 100 + 7 * math.sin(2 * math.pi * (t - 600) / 40 + math.pi / 2))
    g = _growth(samples, warmup_s=60)
    assert samples[-1][1] / _MIB > 106  # the crest a three-sample median would have read
    assert abs(g["growth_mib"]) < 1.5 and g["window_s"] == 120
    assert g["peak_mib"] == pytest.approx(107, abs=0.1)


def test_a_steady_leak_shows_almost_whole() -> None:
    """1 MiB/min for the 9 minutes after warm-up: the two windows' medians lie 7 minutes apart."""
    g = _growth(_series(10, lambda t: 100 + t / 60), warmup_s=60)
    assert 6.5 < g["growth_mib"] < 7.5
    assert g["trend_mib_per_min"] == pytest.approx(1.0, abs=0.01)


def test_a_short_soak_uses_quarter_windows_and_too_few_samples_say_so() -> None:
    g = _growth(_series(2, lambda t: 50.0), warmup_s=24)
    assert g["window_s"] == pytest.approx(0.25 * (120 - 25)) and g["growth_mib"] == 0
    assert _growth(_series(0.3, lambda t: 50.0), warmup_s=0)["growth_mib"] is None
