"""Wave ports whose received wave is first reshaped (the ``lcs`` and ``energy-monitor`` modes).

Both schemes keep the matched wave ports of :mod:`common.control` and only change the
wave the port reads: ``ŵ → g·ŵ`` with a gain the scheme computes each tick. Because the
port equations are untouched, the port power stays eq. 5 of the paper,
``P_in = ½|w_sent|² − ½|w_used|²``, with ``w_used`` the *shaped* wave; so the channel-energy
metric (the sum of both ports' net energy) measures exactly what the shaping guarantees.
"""

from __future__ import annotations

from typing import Protocol

from wavetele.common.control import WaveMaster, WaveSlave
from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario
from wavetele.common.waves import Impedance, Vec, zeros

__all__ = ["ShapedWaveMaster", "ShapedWaveSlave", "Shaper", "WaveView", "shaped_wave"]


class Shaper(Protocol):
    """Turns the held received wave into the wave the port uses this tick."""

    started: bool  # has seen a held packet since the last rebase

    def shape(self, rx: ReceivePort) -> Vec:
        """The wave to use, given that ``rx`` holds a packet and the shaper has started."""

    def rebase(self, rx: ReceivePort) -> None:
        """A new sender incarnation: forget the old stream's history."""


def shaped_wave(shaper: Shaper, rx: ReceivePort) -> Vec:
    """The raw wave until a packet is held; the shaper starts on the first one, then shapes every tick."""
    if rx.held is None:
        return rx.w
    if not shaper.started:
        shaper.rebase(rx)
    return shaper.shape(rx)


class WaveView:
    """The two fields of a receive port the wave ports read, carrying the shaped wave."""

    __slots__ = ("W", "w")

    def __init__(self, dof: int):
        self.w: Vec = zeros(dof)
        self.W: Vec = zeros(dof)


class ShapedWaveMaster(WaveMaster):
    """The master wave port fed with ``shaper.shape(rx)`` instead of the raw held wave."""

    def __init__(self, z: Impedance, shaper: Shaper):
        super().__init__(z, None)
        self.shaper = shaper
        self.view = WaveView(z.dof)

    def step(self, x_m: Vec, v_m: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec]:
        self.view.w = shaped_wave(self.shaper, rx)
        return super().step(x_m, v_m, self.view, sigma)  # type: ignore[arg-type]  # reads .w only

    def rebase(self, rx: ReceivePort) -> None:
        self.shaper.rebase(rx)


class ShapedWaveSlave(WaveSlave):
    """The slave wave port (PD, closed-form algebraic loop) fed with the shaped wave."""

    def __init__(self, sc: Scenario, z: Impedance, shaper: Shaper):
        s = sc.slave
        super().__init__(
            z, s.kp_n_m, s.kd_ns_m, s.force_limit_n, s.velocity_limit_m_s, sc.dt, None, sc.control.impedance_matching
        )
        self.shaper = shaper
        self.view = WaveView(z.dof)

    def step(self, x_s: Vec, v_s: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec, Vec]:
        self.view.w = shaped_wave(self.shaper, rx)
        return super().step(x_s, v_s, self.view, sigma)  # type: ignore[arg-type]  # reads .w only

    def rebase(self, rx: ReceivePort) -> None:
        self.shaper.rebase(rx)
