"""Mode ``energy-monitor``: energy-balance monitoring of the received wave.

Y. Yokokohji, T. Imaida, T. Yoshikawa, "Bilateral teleoperation under time-varying
communication delay", IROS 1999, and "Bilateral control with energy balance monitoring
under time-varying communication delay", ICRA 2000.

A wave channel is passive iff the wave energy it hands out never exceeds what was put
in (paper eq. 6). Under a time-varying delay the receiver's zero-order hold breaks that
(a stall replays the held sample), so the receiver meters it directly: every packet
carries the sender's cumulative ``e_wave = Σ ½|w|²Δt`` up to and including its own
sample; the receiver keeps ``E_used = Σ ½|w_used|²Δt`` of what it passed on. With the
held wave ŵ, its tick energy ``e = ½|ŵ|²Δt`` and ``D = e_wave − E_used`` (sent, not yet
passed on), this tick passes ``w_used = g·ŵ`` with

    ``g² = min(g_max², (e + r)/e, (D + E_r)/e)``,   ``r = max(0, D − e)·Δt/τ_r``

* the last term is the monitor: ``E_used ≤ e_wave + E_r`` at all times (``E_r`` = the
  bound ``reserve_j``, which lets a short stall through before the hold is cut);
* ``r`` gives back what was held back — and what was sent but never used (skipped
  samples of a falling delay, lost packets) — over the time constant ``τ_r`` (``refund_s``),
  with the gain bounded by ``g_max``;
* with a constant delay ``D = e`` every tick and ``g = 1``: plain wave control.

Both ports are monitored (the slave meters the master's wave, the master the slave's).
"""

from __future__ import annotations

import math

from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario
from wavetele.common.schemes import register
from wavetele.common.schemes.shaping import ShapedWaveMaster, ShapedWaveSlave
from wavetele.common.waves import Impedance, Vec, dot

__all__ = ["EnergyMonitor"]


class EnergyMonitor:
    """Passes on at most the wave energy received (+ reserve); refunds the balance (O(1) per tick)."""

    def __init__(self, dt: float, reserve_j: float, refund_s: float, gain_max: float):
        self.dt = dt
        self.reserve = reserve_j
        self.refund = dt / refund_s
        self.g2_max = gain_max * gain_max
        self.base = 0.0  # the sender's e_wave before the stream we monitor began
        self.used = 0.0  # E_used since then
        self.gain = 1.0
        self.started = False

    def sent(self, rx: ReceivePort) -> float:
        """Wave energy sent (up to the held sample) since the monitor started, as the packets report it."""
        return 0.0 if rx.held is None else rx.held.e_wave - self.base

    def rebase(self, rx: ReceivePort) -> None:
        """Start metering afresh: the held sample counts as sent and not yet used."""
        held = rx.held
        self.started = held is not None
        if held is not None:
            self.base = held.e_wave - 0.5 * dot(rx.w, rx.w) * self.dt
            self.used = 0.0

    def shape(self, rx: ReceivePort) -> Vec:
        held = rx.held
        w = rx.w
        e = 0.5 * dot(w, w) * self.dt
        if e <= 0.0:
            self.gain = 1.0
            return w
        owed = held.e_wave - self.base - self.used
        want = e + (owed - e) * self.refund if owed > e else e
        g2 = min(self.g2_max, want / e, (owed + self.reserve) / e)
        if g2 <= 0.0:
            self.gain = 0.0
            return 0.0 * w
        self.used += g2 * e
        self.gain = g = math.sqrt(g2)
        return g * w


def _monitor(sc: Scenario) -> EnergyMonitor:
    p = sc.control.schemes.energy_monitor
    return EnergyMonitor(sc.dt, p.reserve_j, p.refund_s, p.gain_max)


def _master(sc: Scenario, z: Impedance) -> ShapedWaveMaster:
    return ShapedWaveMaster(z, _monitor(sc))


def _slave(sc: Scenario, z: Impedance) -> ShapedWaveSlave:
    return ShapedWaveSlave(sc, z, _monitor(sc))


register("energy-monitor", _master, _slave)
