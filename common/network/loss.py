"""Loss models in tc-netem's conventions, with their analytic loss rate and mean burst length.

Each model is a Markov chain over hidden states: packet k is lost with the probability of
the state it sees, and the chain steps once per packet. A "burst" is a run of consecutive
lost packets, so its mean length is P(loss) / P(loss after a delivered packet).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from wavetele.common.config import param

__all__ = [
    "BernoulliLoss",
    "FourStateLoss",
    "GilbertElliottLoss",
    "Loss",
    "LossProcess",
    "NoLoss",
    "loss_process",
]


class _Chain:
    """Stationary statistics shared by every loss model (see the module docstring)."""

    def chain(self) -> tuple[np.ndarray, np.ndarray]:
        """Transition matrix ``P`` (row = from, starting state first) and loss probability per state."""
        raise NotImplementedError

    def stationary_loss_rate(self) -> float:
        """Long-run share of packets lost."""
        P, lost = self.chain()
        return float(_stationary(P) @ lost)

    def mean_burst_length(self) -> float:
        """Mean number of consecutive lost packets (nan without loss, inf if a burst never ends)."""
        P, lost = self.chain()
        pi = _stationary(P)
        p_loss = float(pi @ lost)
        if p_loss == 0:
            return math.nan
        p_loss_loss = float((pi * lost) @ P @ lost)
        starts = p_loss - p_loss_loss
        return math.inf if starts <= 1e-15 else p_loss / starts


def _stationary(P: np.ndarray) -> np.ndarray:
    """Stationary distribution of the chain started in state 0 (states it cannot reach get 0)."""
    n = len(P)
    reach, frontier = {0}, [0]
    while frontier:
        i = frontier.pop()
        for j in np.flatnonzero(P[i] > 0):
            if int(j) not in reach:
                reach.add(int(j))
                frontier.append(int(j))
    idx = sorted(reach)
    sub = P[np.ix_(idx, idx)]
    a = sub.T - np.eye(len(idx))
    a[-1, :] = 1.0
    b = np.zeros(len(idx))
    b[-1] = 1.0
    pi = np.zeros(n)
    pi[idx] = np.linalg.solve(a, b)
    return pi


@dataclass(frozen=True)
class NoLoss(_Chain):
    """No random loss."""

    kind: Literal["none"] = "none"

    def chain(self) -> tuple[np.ndarray, np.ndarray]:
        return np.ones((1, 1)), np.zeros(1)


@dataclass(frozen=True)
class BernoulliLoss(_Chain):
    """Each packet lost independently with probability ``p`` (tc's ``loss random``)."""

    kind: Literal["bernoulli"] = "bernoulli"
    p: float = param(0.0, "Loss probability per packet.", ge=0.0, le=1.0)

    def chain(self) -> tuple[np.ndarray, np.ndarray]:
        return np.ones((1, 1)), np.array([self.p])


@dataclass(frozen=True)
class GilbertElliottLoss(_Chain):
    """Two states, good and bad (tc's ``loss gemodel p r 1-h 1-k``); starts good.

    A packet is lost with the loss probability of the current state (``loss_in_good`` = 1−k,
    ``loss_in_bad`` = 1−h), then the state moves good → bad with ``p`` or bad → good with ``r``.
    The defaults (1−h = 1, 1−k = 0) give the simple Gilbert model: mean burst length 1/r.
    """

    kind: Literal["gilbert-elliott"] = "gilbert-elliott"
    p: float = param(0.0, "P(good → bad) per packet.", ge=0.0, le=1.0)
    r: float = param(1.0, "P(bad → good) per packet (mean sojourn in bad = 1/r packets).", gt=0.0, le=1.0)
    loss_in_good: float = param(0.0, "Loss probability in the good state (tc's 1−k).", ge=0.0, le=1.0)
    loss_in_bad: float = param(1.0, "Loss probability in the bad state (tc's 1−h).", ge=0.0, le=1.0)

    def chain(self) -> tuple[np.ndarray, np.ndarray]:
        P = np.array([[1 - self.p, self.p], [self.r, 1 - self.r]])
        return P, np.array([self.loss_in_good, self.loss_in_bad])


@dataclass(frozen=True)
class FourStateLoss(_Chain):
    """tc's ``loss state p13 p31 p32 p23 p14`` (the GI model of Salsano et al.); starts in state 1.

    States: 1 = delivered in a gap period, 2 = delivered within a burst period, 3 = lost within
    a burst period, 4 = isolated loss in a gap period. Before each packet the chain moves
    1→3 (p13), 1→4 (p14), 3→1 (p31), 3→2 (p32), 2→3 (p23), 4→1 (always), otherwise it stays;
    the packet is lost when the state entered is 3 or 4. With only ``p13`` (and p31 = 1 − p13)
    it is Bernoulli; with p32 = p14 = 0 it is a two-state Gilbert chain.
    """

    kind: Literal["4-state"] = "4-state"
    p13: float = param(0.0, "P(1 → 3): a burst period starts.", ge=0.0, le=1.0)
    p31: float = param(1.0, "P(3 → 1): the burst period ends.", ge=0.0, le=1.0)
    p32: float = param(0.0, "P(3 → 2): a delivered packet inside the burst period.", ge=0.0, le=1.0)
    p23: float = param(1.0, "P(2 → 3): back to losses inside the burst period.", ge=0.0, le=1.0)
    p14: float = param(0.0, "P(1 → 4): an isolated loss.", ge=0.0, le=1.0)

    def __post_init__(self) -> None:
        if self.p13 + self.p14 > 1:
            raise ValueError(f"p13 + p14 = {self.p13 + self.p14} exceeds 1")
        if self.p31 + self.p32 > 1:
            raise ValueError(f"p31 + p32 = {self.p31 + self.p32} exceeds 1")
        if self.p13 > 0 and self.p31 == 0:
            raise ValueError("p31 must be > 0 when p13 > 0: a burst period would never end")
        if self.p32 > 0 and self.p23 == 0:
            raise ValueError("p23 must be > 0 when p32 > 0: the chain would stay in state 2 forever")

    def chain(self) -> tuple[np.ndarray, np.ndarray]:
        P = np.array(
            [
                [1 - self.p13 - self.p14, 0.0, self.p13, self.p14],
                [0.0, 1 - self.p23, self.p23, 0.0],
                [self.p31, self.p32, 1 - self.p31 - self.p32, 0.0],
                [1.0, 0.0, 0.0, 0.0],
            ]
        )
        return P, np.array([0.0, 0.0, 1.0, 1.0])


Loss = NoLoss | BernoulliLoss | GilbertElliottLoss | FourStateLoss


class LossProcess:
    """Runs one loss model packet by packet; ``state`` survives a change of parameters."""

    def __init__(self, cfg: Loss, draws: Iterator[float], state: int = 0):
        self.cfg = cfg
        self.state = state
        self._u = draws

    def lost(self) -> bool:
        """Whether the next packet is lost; draws a fixed number of uniforms per packet for its kind."""
        return False


class _Bernoulli(LossProcess):
    def lost(self) -> bool:
        return next(self._u) < self.cfg.p


class _GilbertElliott(LossProcess):
    """State 0 = good, 1 = bad; loss by the current state, then the move (as tc's loss_gilb_ell)."""

    def lost(self) -> bool:
        cfg = self.cfg
        if self.state:
            lost = next(self._u) < cfg.loss_in_bad
            if next(self._u) < cfg.r:
                self.state = 0
        else:
            lost = next(self._u) < cfg.loss_in_good
            if next(self._u) < cfg.p:
                self.state = 1
        return lost


class _FourState(LossProcess):
    """States 0..3 stand for tc's 1..4; one uniform picks the move, the state entered decides."""

    def lost(self) -> bool:
        cfg, x, s = self.cfg, next(self._u), self.state
        if s == 0:
            s = 3 if x < cfg.p14 else (2 if x < cfg.p14 + cfg.p13 else 0)
        elif s == 1:
            s = 2 if x < cfg.p23 else 1
        elif s == 2:
            s = 1 if x < cfg.p32 else (0 if x < cfg.p32 + cfg.p31 else 2)
        else:
            s = 0
        self.state = s
        return s >= 2


_PROCESSES: dict[str, type[LossProcess]] = {
    "none": LossProcess,
    "bernoulli": _Bernoulli,
    "gilbert-elliott": _GilbertElliott,
    "4-state": _FourState,
}


def loss_process(cfg: Loss, draws: Iterator[float], previous: LossProcess | None = None) -> LossProcess:
    """A process for ``cfg``; keeps ``previous``'s chain state when the model kind is unchanged."""
    state = previous.state if previous is not None and previous.cfg.kind == cfg.kind else 0
    return _PROCESSES[cfg.kind](cfg, draws, state)
