"""Jitter laws: random offsets added to the profile delay, with a true per-packet correlation.

Every law is written as a map from a standard normal draw ``z`` to an offset in seconds (its
quantile function evaluated at Φ(z)). Feeding it an AR(1) Gaussian sequence
``z_k = ρ·z_{k−1} + √(1−ρ²)·ε_k`` (a Gaussian copula) keeps the marginal law exact while
consecutive packets are correlated; tc-netem's "correlation" instead blends each uniform draw
with the previous one, which narrows the law instead of keeping it.

Widths: ``uniform`` takes a half-width (offsets uniform on [−J, J), like ``tc … delay T J``
without a table); ``normal``, ``pareto`` and ``paretonormal`` take a standard deviation (like
tc with a distribution table) and have zero mean.
"""

from __future__ import annotations

import functools
import math
from bisect import bisect_left
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from wavetele.common.config import ConfigError, param
from wavetele.common.csvseries import is_number, read_lines

__all__ = [
    "PARETO_SHAPE",
    "HistogramJitter",
    "HistogramTable",
    "Jitter",
    "NormalJitter",
    "ParetoJitter",
    "ParetoNormalJitter",
    "UniformJitter",
    "load_histogram",
]

OffsetFn = Callable[[float], float]

PARETO_SHAPE = 3.0
"""Shape α of the Pareto law, as in tc's pareto and paretonormal tables: finite variance, tail ∝ x⁻³."""

_SQRT2 = math.sqrt(2.0)
_PARETO_MEAN = PARETO_SHAPE / (PARETO_SHAPE - 1.0)
_PARETO_STD = math.sqrt(PARETO_SHAPE / ((PARETO_SHAPE - 1.0) ** 2 * (PARETO_SHAPE - 2.0)))
_TINY = 1e-300  # keeps Φ(−z) > 0 beyond z ≈ 38, where erfc underflows
Z_ALLOWANCE = 4.753424308822899
"""Φ⁻¹(1 − 10⁻⁶): the jitter allowance used to size queues is the law's quantile at this z."""

_CORRELATION_DOC = (
    "Lag-1 correlation ρ of the Gaussian copula AR(1) behind the draws (per packet, marginal law kept exact; "
    "the rank correlation of consecutive offsets is (6/π)·asin(ρ/2))."
)


def _standard_pareto(z: float) -> float:
    """Pareto(α) quantile at Φ(z), shifted and scaled to zero mean and unit variance."""
    tail = max(0.5 * math.erfc(z / _SQRT2), _TINY)
    return (tail ** (-1.0 / PARETO_SHAPE) - _PARETO_MEAN) / _PARETO_STD


@dataclass(frozen=True)
class UniformJitter:
    """Offsets uniform on [−jitter_s, jitter_s): tc-netem's ``delay T J`` without a table."""

    kind: Literal["uniform"] = "uniform"
    jitter_s: float = param(0.0, "Half-width J: offsets are uniform on [−J, J).", unit="s", ge=0.0)
    correlation: float = param(0.0, _CORRELATION_DOC, ge=0.0, lt=1.0)

    def offset_fn(self) -> OffsetFn:
        j = self.jitter_s
        return lambda z: j * math.erf(z / _SQRT2)


@dataclass(frozen=True)
class NormalJitter:
    """Normal offsets with zero mean: tc-netem's ``distribution normal``."""

    kind: Literal["normal"] = "normal"
    jitter_s: float = param(0.0, "Standard deviation σ of the offsets.", unit="s", ge=0.0)
    correlation: float = param(0.0, _CORRELATION_DOC, ge=0.0, lt=1.0)

    def offset_fn(self) -> OffsetFn:
        j = self.jitter_s
        return lambda z: j * z


@dataclass(frozen=True)
class ParetoJitter:
    """Pareto offsets (shape α = 3), shifted to zero mean: bounded below at −0.577σ, heavy tail above."""

    kind: Literal["pareto"] = "pareto"
    jitter_s: float = param(0.0, "Standard deviation σ of the offsets.", unit="s", ge=0.0)
    correlation: float = param(0.0, _CORRELATION_DOC, ge=0.0, lt=1.0)

    def offset_fn(self) -> OffsetFn:
        j = self.jitter_s
        return lambda z: j * _standard_pareto(z)


@functools.cache
def paretonormal_scale() -> float:
    """1 / standard deviation of 0.25·Z + 0.75·P(Z) (P the standardised Pareto at the same draw).

    Var = 0.25² + 0.75² + 2·0.25·0.75·E[Z·P(Z)]; E[Z·P(Z)] by Simpson's rule over z ∈ [−10, 10]
    (the integrand is below 1e-12 outside it).
    """
    n, lo, hi = 4000, -10.0, 10.0
    h = (hi - lo) / n
    total = 0.0
    for i in range(n + 1):
        z = lo + i * h
        weight = 1 if i in (0, n) else (4 if i % 2 else 2)
        total += weight * z * math.exp(-0.5 * z * z) * _standard_pareto(z)
    e_zp = total * h / 3 / math.sqrt(2 * math.pi)
    return 1.0 / math.sqrt(0.25**2 + 0.75**2 + 2 * 0.25 * 0.75 * e_zp)


@dataclass(frozen=True)
class ParetoNormalJitter:
    """tc's paretonormal: the quantile 0.25·normal + 0.75·pareto at the same draw, rescaled to σ.

    iproute2's ``paretonormal.c`` adds the two quantile tables entry by entry (the same
    uniform draw feeds both, so it is not a mixture of two populations); here both parts are
    standardised and the sum is rescaled so the offsets have zero mean and standard deviation σ.
    """

    kind: Literal["paretonormal"] = "paretonormal"
    jitter_s: float = param(0.0, "Standard deviation σ of the offsets.", unit="s", ge=0.0)
    correlation: float = param(0.0, _CORRELATION_DOC, ge=0.0, lt=1.0)

    def offset_fn(self) -> OffsetFn:
        j = self.jitter_s * paretonormal_scale()
        return lambda z: j * (0.25 * z + 0.75 * _standard_pareto(z))


@dataclass(frozen=True)
class HistogramTable:
    """A discrete law: sorted ``values`` (s) taken with cumulative probabilities ``cumulative``."""

    values: tuple[float, ...]
    cumulative: tuple[float, ...]
    source: str = ""

    def mean(self) -> float:
        return sum(v * p for v, p in zip(self.values, self._probabilities(), strict=True))

    def std(self) -> float:
        m = self.mean()
        return math.sqrt(sum((v - m) ** 2 * p for v, p in zip(self.values, self._probabilities(), strict=True)))

    def _probabilities(self) -> list[float]:
        return [b - a for a, b in zip((0.0, *self.cumulative[:-1]), self.cumulative, strict=True)]


def load_histogram(path: str | Path, *, scale: float = 1.0) -> HistogramTable:
    """Read a jitter law: ``value,weight`` lines, or one sample value per line (weight 1).

    Values are multiplied by ``scale`` (0.001 for milliseconds). Cells may be separated by
    commas, semicolons, tabs or spaces; ``#`` starts a comment; a first line without numbers
    is a header. Bad lines raise :class:`ConfigError` naming the file and the line.
    """
    source, lines = read_lines(path, "histogram file")
    weights: dict[float, float] = {}
    seen_content = False
    for n, raw in enumerate(lines, start=1):
        cells = raw.split("#", 1)[0].replace(",", " ").replace(";", " ").split()
        if not cells:
            continue
        if not seen_content:
            seen_content = True
            if not any(is_number(c) for c in cells):
                continue
        if len(cells) > 2:
            raise ConfigError(source, f"line {n}", f"expected 'value,weight' or one value, got {raw!r}")
        value = _finite(cells[0], source, n, "value")
        weight = _finite(cells[1], source, n, "weight") if len(cells) == 2 else 1.0
        if weight < 0:
            raise ConfigError(source, f"line {n}", f"weight must not be negative, got {cells[1]!r}")
        if weight > 0:
            weights[value * scale] = weights.get(value * scale, 0.0) + weight
    total = sum(weights.values())
    if total <= 0:
        raise ConfigError(source, "", "histogram holds no value with a positive weight")
    values = tuple(sorted(weights))
    running, cumulative = 0.0, []
    for v in values:
        running += weights[v]
        cumulative.append(running / total)
    cumulative[-1] = 1.0
    return HistogramTable(values, tuple(cumulative), source)


def _finite(text: str, source: str, line: int, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ConfigError(source, f"line {line}", f"expected a number as the {what}, got {text!r}") from None
    if not math.isfinite(x):
        raise ConfigError(source, f"line {line}", f"expected a finite {what}, got {text!r}")
    return x


@dataclass(frozen=True)
class HistogramJitter:
    """A custom discrete law read from a file (see :func:`load_histogram`).

    With ``jitter_s = 0`` the file's values are the offsets as they are (a non-zero mean adds
    to the delay); with ``jitter_s > 0`` they are first shifted and scaled to zero mean and
    standard deviation ``jitter_s``, as tc-netem's ``maketable`` normalises its samples.
    """

    kind: Literal["histogram"] = "histogram"
    path: str = param("", "Histogram file: 'value,weight' lines or one sample per line.")
    scale: float = param(1.0, "Factor from file units to seconds (0.001 for ms).", gt=0.0)
    jitter_s: float = param(0.0, "Standard deviation σ to rescale the law to; 0 keeps the file's values.", unit="s", ge=0.0)
    correlation: float = param(0.0, _CORRELATION_DOC, ge=0.0, lt=1.0)
    table: HistogramTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError("path must name a histogram file")
        table = load_histogram(self.path, scale=self.scale)
        if self.jitter_s > 0 and table.std() == 0:
            raise ValueError(f"{self.path}: a single value cannot be scaled to jitter_s {self.jitter_s}")
        object.__setattr__(self, "table", table)

    def offset_fn(self) -> OffsetFn:
        table = self.table
        values = table.values
        if self.jitter_s > 0:
            mean, k = table.mean(), self.jitter_s / table.std()
            values = tuple((v - mean) * k for v in values)
        cumulative = table.cumulative
        last = len(values) - 1
        return lambda z: values[min(bisect_left(cumulative, 0.5 * math.erfc(-z / _SQRT2)), last)]


Jitter = UniformJitter | NormalJitter | ParetoJitter | ParetoNormalJitter | HistogramJitter


def allowance_s(jitter: Jitter | None) -> float:
    """How far above the profile the jitter reaches, for queue sizing: its 1 − 10⁻⁶ quantile (≥ 0)."""
    return 0.0 if jitter is None else max(0.0, jitter.offset_fn()(Z_ALLOWANCE))
