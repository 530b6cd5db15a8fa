"""Network impairment model: per-direction delay, jitter, loss, blackouts, duplication, rate and queue.

Pure and deterministic (no I/O, no clocks): the lockstep simulator and the real-time netem
proxy both ask a :class:`LinkModel` what happens to each packet and when it leaves.
"""

from wavetele.common.network.blackouts import Blackouts, BlackoutSchedule, blackout_windows, iter_windows
from wavetele.common.network.config import LinkConfig, NetworkConfig, QueueLimits
from wavetele.common.network.jitter import (
    PARETO_SHAPE,
    HistogramJitter,
    HistogramTable,
    Jitter,
    NormalJitter,
    ParetoJitter,
    ParetoNormalJitter,
    UniformJitter,
    load_histogram,
)
from wavetele.common.network.link import FATES, Decision, Fate, LinkModel, LinkStats
from wavetele.common.network.loss import BernoulliLoss, FourStateLoss, GilbertElliottLoss, Loss, NoLoss

__all__ = [
    "FATES",
    "PARETO_SHAPE",
    "BernoulliLoss",
    "BlackoutSchedule",
    "Blackouts",
    "Decision",
    "Fate",
    "FourStateLoss",
    "GilbertElliottLoss",
    "HistogramJitter",
    "HistogramTable",
    "Jitter",
    "LinkConfig",
    "LinkModel",
    "LinkStats",
    "Loss",
    "NetworkConfig",
    "NoLoss",
    "NormalJitter",
    "ParetoJitter",
    "ParetoNormalJitter",
    "QueueLimits",
    "UniformJitter",
    "blackout_windows",
    "iter_windows",
    "load_histogram",
]
