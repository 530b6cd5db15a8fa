"""Helpers of the scheme tests: a receive port fed by a delayed stream, short scenarios.

Everything is pure and fast: no sleeps, no network, no processes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pytest
from wavetele.common.packets import SequenceGate, WavePacket
from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario, apply_overrides, load_scenario

DT = 0.001


def delayed_stream(
    w: np.ndarray, delay_s: np.ndarray, *, lost: np.ndarray | None = None, dt: float = DT
) -> Iterator[ReceivePort]:
    """A receive port, once per receiver tick, holding what a FIFO link with delay ``delay_s[k]`` delivered.

    Sample k carries the sender's cumulative wave energy ``e_wave = Σ_{i≤k} ½w_i²·Δt``.
    The port's tick is closed when the consumer asks for the next one.
    """
    n = len(w)
    due = np.ceil(np.maximum.accumulate(np.arange(n) + delay_s / dt) - 1e-9).astype(int)  # FIFO: bursts, no overtaking
    e_wave = np.cumsum(0.5 * w * w * dt)
    big_w = np.cumsum(w * dt)
    arrivals: dict[int, list[int]] = {}
    for k in range(n):
        if lost is None or not lost[k]:
            arrivals.setdefault(int(due[k]), []).append(k)
    port = ReceivePort(1, dt, None, SequenceGate(max_ahead=1 << 30))
    dt_ns = round(dt * 1e9)
    for j in range(n):
        for k in arrivals.get(j, ()):
            port.receive(WavePacket("t", 0, 1, k, k, k * dt_ns, float(w[k]), float(big_w[k]), float(e_wave[k])), j * dt_ns)
        yield port
        port.end_tick(j)


@pytest.fixture
def stream() -> Callable[..., Iterator[ReceivePort]]:
    return delayed_stream


def short_scenario(name: str, *overrides: str) -> Scenario:
    """A shipped scenario with overrides (``key=value`` as for ``wavetele sim --set``)."""
    return apply_overrides(load_scenario(name), list(overrides))


@pytest.fixture
def scenario() -> Callable[..., Scenario]:
    return short_scenario
