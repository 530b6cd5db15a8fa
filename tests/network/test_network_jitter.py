"""Jitter laws: exact marginals (KS at α = 0.01 against CDFs built with scipy) and true correlation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats
from wavetele.common.delay_profiles import Constant
from wavetele.common.network import (
    HistogramJitter,
    LinkConfig,
    NormalJitter,
    ParetoJitter,
    ParetoNormalJitter,
    UniformJitter,
)
from wavetele.common.network.jitter import allowance_s, paretonormal_scale

ALPHA = 0.01
BASE_S = 1.0  # far above any negative jitter, so the clamp at 0 never acts
J = 0.01
N = 20_000


def _pareto_law(sigma: float):
    s = sigma / math.sqrt(0.75)  # Pareto(3) has mean 1.5 and variance 0.75
    return stats.pareto(3.0, loc=-1.5 * s, scale=s)


def _paretonormal_cdf(sigma: float):
    """CDF of tc's 0.25·normal + 0.75·pareto quantile mix, standardised with scipy's own integrals."""

    def mix(z):
        return 0.25 * z + 0.75 * (stats.pareto.isf(stats.norm.sf(z), 3.0) - 1.5) / math.sqrt(0.75)

    var, _ = integrate.quad(lambda z: mix(z) ** 2 * stats.norm.pdf(z), -12, 12, limit=200)
    z = np.linspace(-9, 9, 400_001)
    x = sigma * mix(z) / math.sqrt(var)
    return lambda v: np.interp(v, x, stats.norm.cdf(z))


LAWS = {
    "uniform": (UniformJitter, stats.uniform(loc=-J, scale=2 * J).cdf),
    "normal": (NormalJitter, stats.norm(0, J).cdf),
    "pareto": (ParetoJitter, _pareto_law(J).cdf),
    "paretonormal": (ParetoNormalJitter, _paretonormal_cdf(J)),
}
SEEDS = {UniformJitter: 1, NormalJitter: 2, ParetoJitter: 3, ParetoNormalJitter: 4}


def _offsets(run_link, law, n: int, correlation: float = 0.0) -> np.ndarray:
    """Offsets of n packets; each law gets its own seed so the laws are tested on different draws."""
    cfg = LinkConfig(delay=Constant(value_s=BASE_S), jitter=law(jitter_s=J, correlation=correlation))
    return run_link(cfg, n, seed=SEEDS[law]).planned() - BASE_S


@pytest.mark.parametrize("name", LAWS)
def test_marginal_matches_law(run_link, name):
    law, cdf = LAWS[name]
    x = _offsets(run_link, law, N)
    assert stats.kstest(x, cdf).pvalue > ALPHA


@pytest.mark.parametrize("name", LAWS)
def test_ks_rejects_the_other_laws(run_link, name):
    """The test has power: the same samples fail against every other law of the same width."""
    law, _ = LAWS[name]
    x = _offsets(run_link, law, N)
    for other, (_, cdf) in LAWS.items():
        if other != name:
            assert stats.kstest(x, cdf).pvalue < 1e-6, other


def test_normal_width_is_a_standard_deviation(run_link):
    x = _offsets(run_link, NormalJitter, 100_000)
    assert abs(x.mean()) < 4 * J / math.sqrt(len(x))
    assert x.std() == pytest.approx(J, rel=0.01)


def test_pareto_reference_law_has_zero_mean_and_sigma():
    """The KS oracle for pareto is right; sample moments of a shape-3 tail converge too slowly to test."""
    law = _pareto_law(J)
    assert law.mean() == pytest.approx(0.0, abs=1e-15)
    assert law.std() == pytest.approx(J, rel=1e-12)
    assert law.support()[0] == pytest.approx(-J / math.sqrt(3), rel=1e-12)


def test_uniform_width_is_a_half_width(run_link):
    x = _offsets(run_link, UniformJitter, N)
    assert x.min() >= -J and x.max() < J
    assert x.min() < -0.999 * J and x.max() > 0.999 * J


def test_paretonormal_scale_matches_scipy():
    def mix(z):
        return 0.25 * z + 0.75 * (stats.pareto.isf(stats.norm.sf(z), 3.0) - 1.5) / math.sqrt(0.75)

    var, _ = integrate.quad(lambda z: mix(z) ** 2 * stats.norm.pdf(z), -12, 12, limit=200)
    assert paretonormal_scale() == pytest.approx(1 / math.sqrt(var), rel=1e-9)


@pytest.mark.parametrize("name", LAWS)
def test_correlation_is_true_and_keeps_the_marginal(run_link, name):
    rho = 0.7
    law, cdf = LAWS[name]
    x = _offsets(run_link, law, 100_000, correlation=rho)
    # Gaussian copula: rank correlation of neighbours is exactly (6/π)·asin(ρ/2)
    spearman = stats.spearmanr(x[:-1], x[1:]).statistic
    assert spearman == pytest.approx(6 / math.pi * math.asin(rho / 2), abs=0.01)
    if name == "normal":
        assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(rho, abs=0.01)
    # every 20th sample is nearly independent (ρ^20 < 0.001), so KS applies
    assert stats.kstest(x[::20], cdf).pvalue > ALPHA


def test_uncorrelated_is_uncorrelated(run_link):
    x = _offsets(run_link, NormalJitter, 50_000)
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 4 / math.sqrt(len(x))


def _histogram_file(tmp_path, text: str) -> str:
    path = tmp_path / "jitter.csv"
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_histogram_values_as_they_are(run_link, tmp_path):
    values, weights = np.array([0.001, 0.002, 0.005, 0.02]), np.array([5.0, 3.0, 1.5, 0.5])
    path = _histogram_file(tmp_path, "value_s,weight\n" + "".join(f"{v},{w}\n" for v, w in zip(values, weights, strict=True)))
    cfg = LinkConfig(delay=Constant(value_s=0.0), jitter=HistogramJitter(path=path))
    x = run_link(cfg, N).planned()
    assert set(np.unique(x)) == set(values)
    observed = np.array([(x == v).sum() for v in values])
    expected = weights / weights.sum() * len(x)
    assert stats.chisquare(observed, expected).pvalue > ALPHA
    wrong = np.full(len(values), len(x) / len(values))
    assert stats.chisquare(observed, wrong).pvalue < 1e-6


def test_histogram_samples_rescaled_like_tc_tables(run_link, tmp_path):
    samples = [3, 1, 4, 1, 5, 9, 2, 6, 5, 3, 5]  # one value per line, in ms
    path = _histogram_file(tmp_path, "# ping deviations\n" + "\n".join(map(str, samples)) + "\n")
    jitter = HistogramJitter(path=path, scale=0.001, jitter_s=J, correlation=0.5)
    x = run_link(LinkConfig(delay=Constant(value_s=BASE_S), jitter=jitter), 50_000).planned() - BASE_S
    s = np.array(samples, dtype=float)
    atoms = (s - s.mean()) / s.std() * J
    assert np.isclose(x[:, None], atoms[None, :], rtol=0, atol=1e-12).any(axis=1).all()
    assert x.mean() == pytest.approx(0.0, abs=J * 0.03)
    assert x.std() == pytest.approx(J, rel=0.03)
    assert stats.spearmanr(x[:-1], x[1:]).statistic > 0.3


def test_allowance_is_the_one_in_a_million_quantile():
    z = stats.norm.isf(1e-6)
    assert allowance_s(None) == 0.0
    assert allowance_s(UniformJitter(jitter_s=J)) == pytest.approx(J * (1 - 2e-6))
    assert allowance_s(NormalJitter(jitter_s=J)) == pytest.approx(J * z)
    assert allowance_s(ParetoJitter(jitter_s=J)) == pytest.approx(_pareto_law(J).isf(1e-6), rel=1e-6)
