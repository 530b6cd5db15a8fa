"""Network impairment configuration: one ``LinkConfig`` per direction inside a ``NetworkConfig``.

The impairment laws live next to their models (``jitter``, ``loss``, ``blackouts``) and are
re-exported here, so ``common.network.config`` names every table of the ``[network]`` config.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Literal

from wavetele.common.config import param, to_dict
from wavetele.common.delay_profiles import Constant, DelayProfile
from wavetele.common.network.blackouts import Blackouts
from wavetele.common.network.jitter import (
    HistogramJitter,
    Jitter,
    NormalJitter,
    ParetoJitter,
    ParetoNormalJitter,
    UniformJitter,
    allowance_s,
)
from wavetele.common.network.loss import BernoulliLoss, FourStateLoss, GilbertElliottLoss, Loss, NoLoss

__all__ = [
    "BernoulliLoss",
    "Blackouts",
    "FourStateLoss",
    "GilbertElliottLoss",
    "HistogramJitter",
    "Jitter",
    "LinkConfig",
    "Loss",
    "NetworkConfig",
    "NoLoss",
    "NormalJitter",
    "ParetoJitter",
    "ParetoNormalJitter",
    "QueueLimits",
    "UniformJitter",
]

MIN_AUTO_QUEUE_PACKETS = 1000  # tc-netem's default limit: the floor of the automatic one
MIN_AUTO_QUEUE_S = 1.0


@dataclass(frozen=True)
class QueueLimits:
    """Resolved queue limits of a link (automatic ones filled in); 0 bytes = no byte limit."""

    packets: int
    bytes: int
    seconds: float


@dataclass(frozen=True)
class LinkConfig:
    """One direction of the emulated network."""

    delay: DelayProfile = param(
        doc="One-way delay profile T(t), evaluated when a packet enters the link (its arrival, or the end of a hold blackout). "
        "Default: constant 0 s.",
        default_factory=Constant,
    )
    jitter: Jitter | None = param(None, "Random offset added to T(t) per packet (absent = none).")
    loss: Loss = param(doc="Random loss model. Default: none.", default_factory=NoLoss)
    blackouts: Blackouts = param(doc="Windows in which the link carries nothing. Default: none.", default_factory=Blackouts)
    duplicate: float = param(
        0.0, "Probability that a delivered packet is sent twice (the copy gets its own jitter).", ge=0.0, le=1.0
    )
    ordering: Literal["fifo", "free"] = param(
        "fifo",
        "fifo: no packet leaves before one that arrived earlier (a falling delay makes bursts). "
        "free: each packet leaves at its own time (jitter and a falling delay reorder).",
    )
    rate_bps: float = param(0.0, "Link rate for serialisation (0 = unlimited).", unit="bit/s", ge=0.0)
    overhead_bytes: int = param(
        0, "Bytes added to each packet's size for the rate and the byte limit (e.g. 28 for UDP/IPv4).", unit="B", ge=0
    )
    queue_packets: int = param(
        0,
        "Most packets in flight, i.e. admitted and not yet due (0 = automatic: max(1000, ⌈2·D·rate_hint_hz⌉), D = longest planned delay).",
        ge=0,
    )
    queue_bytes: int = param(0, "Most bytes in flight, overhead included (0 = no limit).", unit="B", ge=0)
    queue_s: float = param(0.0, "Longest time from arrival to release (0 = automatic: max(1 s, 2·D)).", unit="s", ge=0.0)
    rate_hint_hz: float = param(1000.0, "Expected packet rate, to size the automatic queue limits.", unit="Hz", gt=0.0)
    trace_loss: bool = param(True, "With a trace delay profile, packets sent at samples marked lost are lost.")

    def max_delay_s(self) -> float:
        """The longest delay the configuration plans: profile bound + jitter allowance + longest hold."""
        hold = self.blackouts.longest_window_s() if self.blackouts.policy == "hold" else 0.0
        return self.delay.bound_s() + allowance_s(self.jitter) + hold

    def automatic_queue_limits(self) -> QueueLimits:
        """What the automatic limits are: twice the maximum delay at ``rate_hint_hz``.

        Packets = max(1000, ⌈2·D·rate_hint_hz⌉), seconds = max(1 s, 2·D), with D = :meth:`max_delay_s`,
        so the configured delays never overflow the queue by themselves; no byte limit.
        """
        d = self.max_delay_s()
        return QueueLimits(max(MIN_AUTO_QUEUE_PACKETS, math.ceil(2 * d * self.rate_hint_hz)), 0, max(MIN_AUTO_QUEUE_S, 2 * d))

    def queue_limits(self) -> QueueLimits:
        """The limits in force: the configured ones, automatic ones where they are 0."""
        auto = self.automatic_queue_limits()
        return QueueLimits(self.queue_packets or auto.packets, self.queue_bytes, self.queue_s or auto.seconds)


@dataclass(frozen=True)
class NetworkConfig:
    """Both directions of the emulated network and the seed of all their random streams."""

    seed: int = param(0, "Seed of every random stream (independent per direction and impairment).", ge=0)
    forward: LinkConfig = param(doc="Master → slave.", default_factory=LinkConfig)
    backward: LinkConfig = param(doc="Slave → master.", default_factory=LinkConfig)

    def config_hash(self) -> str:
        """First 16 hex digits of the sha256 of the canonical JSON of the config, for run records."""
        text = json.dumps(to_dict(self), sort_keys=True, separators=(",", ":"), ensure_ascii=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
