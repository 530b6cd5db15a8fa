"""Energy bookkeeping for passivity (paper eq. 1–8).

Each port meters the power flowing *into the channel* at its side (master: ẋ_m·F_m;
slave: −ẋ_sd·F_s) split into its positive and negative parts, plus the energy of the
wave it sends (Σ ½w²·dt). The channel's stored energy is the sum of both ports' net
energy; a passive channel never lets it fall below zero (eq. 6). For a pure delay it
equals the energy of the waves in flight, eq. 8 (see :func:`stored_in_flight`).
"""

from __future__ import annotations

import numpy as np
from wavetele.common.waves import Vec, dot

__all__ = ["PortEnergy", "stored_in_flight"]


class PortEnergy:
    """Cumulative energies at one port of the communication channel."""

    __slots__ = ("dt", "e_in", "e_out", "e_wave_received", "e_wave_sent")

    def __init__(self, dt: float):
        self.dt = dt
        self.e_in = 0.0  # Σ max(P, 0)·dt, P = power into the channel here
        self.e_out = 0.0  # Σ max(−P, 0)·dt
        self.e_wave_sent = 0.0  # Σ ½|w_out|²·dt
        self.e_wave_received = 0.0  # Σ ½|w_in|²·dt of the wave actually used

    def step(self, power_in: float, w_out: Vec, w_in: Vec) -> None:
        dt = self.dt
        if power_in >= 0.0:
            self.e_in += power_in * dt
        else:
            self.e_out -= power_in * dt
        self.e_wave_sent += 0.5 * dot(w_out, w_out) * dt
        self.e_wave_received += 0.5 * dot(w_in, w_in) * dt

    @property
    def net(self) -> float:
        return self.e_in - self.e_out


def stored_in_flight(e_sent: np.ndarray, delay_ticks: np.ndarray) -> np.ndarray:
    """Eq. 8: ``E_store(t) = ∫_{t−T}^{t} ½u² dτ`` from a cumulative sent-energy series."""
    idx = np.arange(len(e_sent)) - np.asarray(delay_ticks, dtype=int)
    before = np.where(idx >= 0, e_sent[np.clip(idx, 0, None)], 0.0)
    return e_sent - before
