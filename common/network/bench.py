"""Micro-benchmark of :meth:`LinkModel.admit`, for the project's ``bench`` command (not for tests)."""

from __future__ import annotations

import statistics
import time

from wavetele.common.delay_profiles import Constant, Fluctuation
from wavetele.common.network.config import GilbertElliottLoss, LinkConfig, NormalJitter
from wavetele.common.network.link import LinkModel

__all__ = ["BENCH_CONFIGS", "admit_cost_us"]

BENCH_CONFIGS: dict[str, LinkConfig] = {
    "constant delay": LinkConfig(delay=Constant(value_s=0.1)),
    "jitter+GE loss+dup+fifo+rate": LinkConfig(
        delay=Constant(value_s=0.1),
        jitter=NormalJitter(jitter_s=0.005, correlation=0.5),
        loss=GilbertElliottLoss(p=0.01, r=0.3, loss_in_good=0.001, loss_in_bad=0.5),
        duplicate=0.01,
        ordering="fifo",
        rate_bps=10e6,
        overhead_bytes=28,
    ),
    "fluctuation delay (numpy profile)": LinkConfig(delay=Fluctuation()),
}


def admit_cost_us(cfg: LinkConfig, n: int = 50_000, *, rate_hz: float = 1000.0, size_bytes: int = 133, block: int = 100) -> float:
    """Median cost of one ``admit`` in µs, over blocks of ``block`` calls (packets ``1/rate_hz`` apart)."""
    model = LinkModel(cfg, seed=1, direction="forward")
    admit = model.admit
    costs = []
    k = 0
    for _ in range(max(1, n // block)):
        start = time.perf_counter()
        for _ in range(block):
            admit(k / rate_hz, size_bytes)
            k += 1
        costs.append((time.perf_counter() - start) / block * 1e6)
    return statistics.median(costs)
