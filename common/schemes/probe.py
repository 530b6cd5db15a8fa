"""A probe dither on the master's transmitted wave, so the slave can identify the delay at rest.

The paper's operator follows a square wave: between edges the master rests, the wave is
≈ 0 and the cross-correlation (eq. 18) has nothing to lock on, however the delay moves
meanwhile (the NOTES' "add a small probe dither"). With ``control.schemes.probe.amplitude``
a > 0 the master sends ``u_m + d`` with a differenced pseudo-random binary sequence

    ``d = a·(p_c − p_{c−1})/2 ∈ {−a, 0, a}``,  ``p_c = ±1`` drawn per chip of ``chip_s``,

the same on every DOF. It is broadband (a sharp correlation peak: +1 at the delay, −½ one
chip either side) and its integral telescopes, ``Σd·Δt = a·chip·(p_c − p_0)/2``, so it
never drifts the slave: the commanded position moves by at most ``a·chip_s/√(2b)``.

Energy: the port equations are unchanged and the dither is sent on top, so the power
into the channel grows by ``½|u + d|² − ½|u|²`` — the metric counts the probe's energy
as the master's input. Wave-variable modes only (elsewhere ``w`` is a velocity and the
dither would be a motion command); amplitude 0 builds the mode's own coupler, untouched.
"""

from __future__ import annotations

import random

from wavetele.common.config import ConfigError
from wavetele.common.control import MasterCoupler
from wavetele.common.receiver import ReceivePort, project
from wavetele.common.scenario import Scenario
from wavetele.common.schemes import SCHEMES, MasterFactory, energy_monitor, lcs, pd_delay, register, tdpa  # noqa: F401  (wrapped below)
from wavetele.common.waves import Impedance, Vec

__all__ = ["WAVE_MODES", "Dither", "ProbedMaster"]

WAVE_MODES = ("wave", "wave-integral", "wave-integral-id", "lcs", "energy-monitor")


class Dither:
    """The differenced PRBS, one value per tick (O(1), seeded: the same run gives the same probe)."""

    def __init__(self, amplitude: float, chip_ticks: int, seed: int):
        self.half = 0.5 * amplitude
        self.chip = max(1, chip_ticks)
        self.rng = random.Random(seed)
        self.count = 0
        self.prev = 1
        self.value = 0.0

    def next(self) -> float:
        if self.count == 0:
            p = 1 if self.rng.getrandbits(1) else -1
            self.value = self.half * (p - self.prev)
            self.prev = p
        self.count = self.count + 1 if self.count + 1 < self.chip else 0
        return self.value


class ProbedMaster(MasterCoupler):
    """Any wave master, with the dither added to what it sends and to its port power."""

    def __init__(self, inner: MasterCoupler, dither: Dither, dof: int):
        self.inner = inner
        self.dither = dither
        self.dof = dof
        self.compensator = inner.compensator

    @property
    def w_used(self) -> Vec:  # type: ignore[override]
        return self.inner.w_used

    def rebase(self, rx: ReceivePort) -> None:
        self.inner.rebase(rx)

    def step(self, x_m: Vec, v_m: Vec, rx: ReceivePort, sigma: float) -> tuple[Vec, Vec]:
        f, u = self.inner.step(x_m, v_m, rx, sigma)
        d = self.dither.next()
        self.power_in = self.inner.power_in + d * project(u) + 0.5 * self.dof * d * d
        return f, u + d


def _probed(mode: str, factory: MasterFactory) -> MasterFactory:
    def make(sc: Scenario, z: Impedance) -> MasterCoupler:
        inner = factory(sc, z)
        p = sc.control.schemes.probe
        if p.amplitude == 0.0:
            return inner
        if mode not in WAVE_MODES:
            raise ConfigError(
                "scenario",
                "control.schemes.probe.amplitude",
                f"the probe dither is for the wave modes {', '.join(WAVE_MODES)}, not {mode!r}",
            )
        return ProbedMaster(inner, Dither(p.amplitude, round(p.chip_s / sc.dt), sc.run.seed), sc.run.dof)

    return make


for _mode, (_master, _slave) in list(SCHEMES.items()):
    register(_mode, _probed(_mode, _master), _slave)
