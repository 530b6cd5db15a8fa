"""Shared helper: drive a LinkModel with a regular packet stream, as the simulator would."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from wavetele.common.network import Decision, LinkConfig, LinkModel


@dataclass
class Run:
    model: LinkModel
    arrivals: np.ndarray
    decisions: list[list[Decision]]

    def originals(self) -> list[Decision]:
        return [ds[0] for ds in self.decisions]

    def fates(self) -> np.ndarray:
        return np.array([d.fate for d in self.originals()])

    def planned(self) -> np.ndarray:
        return np.array([d.planned_delay_s for d in self.originals()])

    def due(self) -> np.ndarray:
        return np.array([d.due_s for d in self.originals()])

    def key(self) -> list[tuple]:
        """Bit-exact, nan-safe form of every decision."""
        return [(d.copy, d.fate, repr(d.planned_delay_s), repr(d.due_s)) for ds in self.decisions for d in ds]


RunLink = Callable[..., Run]


@pytest.fixture
def run_link() -> RunLink:
    def run(
        cfg: LinkConfig, n: int, *, seed: int = 0, rate_hz: float = 1000.0, size: int = 133, direction: str = "forward"
    ) -> Run:
        model = LinkModel(cfg, seed=seed, direction=direction)
        arrivals = np.arange(n) / rate_hz
        decisions = [model.admit(float(a), size) for a in arrivals]
        return Run(model, arrivals, decisions)

    return run
