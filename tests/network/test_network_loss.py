"""Loss models: simulated loss rates and burst lengths against closed forms written out here."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wavetele.common.delay_profiles import Constant
from wavetele.common.network import BernoulliLoss, FourStateLoss, GilbertElliottLoss, LinkConfig, NoLoss


def _lost(run_link, loss, n: int, seed: int = 0) -> np.ndarray:
    run = run_link(LinkConfig(delay=Constant(value_s=0.01), loss=loss), n, seed=seed)
    lost = run.fates() == "loss"
    stats = run.model.stats
    assert stats.fates["loss"] == stats.lost_packets == lost.sum()
    assert stats.loss_bursts == _bursts(lost).size
    return lost


def _bursts(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True."""
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def _sigma_of_mean(P: np.ndarray, pi: np.ndarray, ell: np.ndarray, n: int) -> float:
    """Standard deviation of the loss share of n packets of a Markov-modulated loss (asymptotic)."""
    p = pi @ ell
    var = p * (1 - p)
    v = ell.copy()
    for _ in range(5000):
        v = P @ v
        var += 2 * ((pi * ell) @ v - p * p)
    return math.sqrt(var / n)


def test_no_loss(run_link):
    assert not _lost(run_link, NoLoss(), 5000).any()
    assert NoLoss().stationary_loss_rate() == 0.0
    assert math.isnan(NoLoss().mean_burst_length())


def test_bernoulli_rate_within_3_sigma(run_link):
    p, n = 0.05, 40_000
    lost = _lost(run_link, BernoulliLoss(p=p), n)
    assert abs(lost.sum() - n * p) <= 3 * math.sqrt(n * p * (1 - p))
    assert BernoulliLoss(p=p).stationary_loss_rate() == pytest.approx(p)
    assert BernoulliLoss(p=p).mean_burst_length() == pytest.approx(1 / (1 - p))
    assert math.isinf(BernoulliLoss(p=1.0).mean_burst_length())


GE = GilbertElliottLoss(p=0.02, r=0.25, loss_in_good=0.005, loss_in_bad=0.7)


def _ge_closed_form(cfg: GilbertElliottLoss):
    P = np.array([[1 - cfg.p, cfg.p], [cfg.r, 1 - cfg.r]])
    pi = np.array([cfg.r, cfg.p]) / (cfg.p + cfg.r)
    ell = np.array([cfg.loss_in_good, cfg.loss_in_bad])
    rate = pi @ ell
    both = (pi * ell) @ P @ ell  # P(packet k and k+1 lost)
    return P, pi, ell, rate, rate / (rate - both)


def test_gilbert_elliott_analytic_values():
    *_, rate, burst = _ge_closed_form(GE)
    assert GE.stationary_loss_rate() == pytest.approx(rate, rel=1e-12)
    assert GE.mean_burst_length() == pytest.approx(burst, rel=1e-12)
    simple = GilbertElliottLoss(p=0.1, r=0.4)
    assert simple.stationary_loss_rate() == pytest.approx(0.1 / 0.5)
    assert simple.mean_burst_length() == pytest.approx(1 / 0.4)


def test_gilbert_elliott_rate_and_bursts(run_link):
    n = 200_000
    P, pi, ell, rate, burst = _ge_closed_form(GE)
    lost = _lost(run_link, GE, n)
    assert abs(lost.mean() - rate) <= 3 * _sigma_of_mean(P, pi, ell, n)
    assert _bursts(lost).mean() == pytest.approx(burst, rel=0.10)


FOUR = FourStateLoss(p13=0.01, p31=0.3, p32=0.2, p23=0.4, p14=0.005)


def _four_closed_form(c: FourStateLoss):
    # balance: π4 = p14·π1, π3·p31 = p13·π1, π2·p23 = p32·π3
    w = np.array([1.0, c.p13 / c.p31 * c.p32 / c.p23, c.p13 / c.p31, c.p14])
    pi = w / w.sum()
    P = np.array(
        [
            [1 - c.p13 - c.p14, 0, c.p13, c.p14],
            [0, 1 - c.p23, c.p23, 0],
            [c.p31, c.p32, 1 - c.p31 - c.p32, 0],
            [1, 0, 0, 0],
        ]
    )
    ell = np.array([0.0, 0.0, 1.0, 1.0])
    rate = pi[2] + pi[3]
    both = (pi * ell) @ P @ ell
    return P, pi, ell, rate, rate / (rate - both)


def test_four_state_analytic_values():
    *_, rate, burst = _four_closed_form(FOUR)
    assert FOUR.stationary_loss_rate() == pytest.approx(rate, rel=1e-12)
    assert FOUR.mean_burst_length() == pytest.approx(burst, rel=1e-12)
    bernoulli = FourStateLoss(p13=0.07, p31=0.93)  # tc: "loss state p13" alone is Bernoulli
    assert bernoulli.stationary_loss_rate() == pytest.approx(0.07)
    assert bernoulli.mean_burst_length() == pytest.approx(1 / 0.93)


def test_four_state_rate_and_bursts(run_link):
    n = 200_000
    P, pi, ell, rate, burst = _four_closed_form(FOUR)
    lost = _lost(run_link, FOUR, n)
    assert abs(lost.mean() - rate) <= 3 * _sigma_of_mean(P, pi, ell, n)
    assert _bursts(lost).mean() == pytest.approx(burst, rel=0.10)


def test_four_state_isolated_losses_are_isolated(run_link):
    lost = _lost(run_link, FourStateLoss(p14=0.05), 20_000)
    assert lost.any() and (_bursts(lost) == 1).all()
