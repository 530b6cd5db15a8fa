"""Mode ``lcs``: the Lozano–Chopra–Spong gain on the received wave under a time-varying delay.

R. Lozano, N. Chopra, M. W. Spong, "Passivation of force reflecting bilateral teleoperators
with time varying delay", Mechatronics'02 (2002); N. Chopra, M. W. Spong, R. Lozano,
"Synchronization of bilateral teleoperators with time delay", Automatica 44 (2008).

A receiver holding ``ŵ(t) = w(t − T(t))`` delivers ``∫½ŵ² dt = ∫½w(s)² ds / (1 − Ṫ)``
(substitute ``s = t − T(t)``): a *rising* delay (Ṫ > 0) stretches the stream — held
samples are replayed — and the channel hands out more wave energy than was put in; a
falling one compresses it and loses energy. (``NOTES.md`` states the signs the other way
round; this is the substitution, and it agrees with the paper's "stretched" Fig. 5.)
Scaling the received wave by ``f`` with

    ``f² ≤ 1 − Ṫ``,   here ``f = min(f_max, √max(0, 1 − Ṫ))``

makes the delivered energy ``∫½f²w(s)²/(1 − Ṫ) ds ≤ ∫½w(s)² ds``: the channel is passive
for any delay that changes, both directions, both ports.

Which T, and how Ṫ is obtained: T is the age of the sample the port holds,
``T(t) = t − t_send(held)``, so ``1 − Ṫ = d t_send(held)/dt`` — the rate at which the held
packet's sender tick advances per receiver tick. It needs neither synchronised clocks
(a constant offset drops out of a derivative) nor the delay estimator (whose τ̂ moves in
10 ms steps every 100 ms: differentiated, that is noise of ±0.1 per step; and the master
has no estimator unless it compensates). Not ``rx.delay_s`` either: that is the transit
time of the held packet, frozen between arrivals, so it misses a stall, where T grows at
rate 1 and ``f`` must be 0. The rate is a moving average over ``rate_window_s``
(M ticks): ``1 − Ṫ ≈ (k_j − k_{j−M})/M``. Per-tick advances are integers (0 while held,
1 normally, many after a burst); averaging them bounds the noise gain by 1/M instead of
the 1/Δt of a one-tick difference, at the price of a lag of M/2 ticks. Over any stretch
the averaged rates sum to the sender ticks consumed, so the delivered energy matches the
sent energy up to that lag, ``≤ M·Δt·max ½ŵ²`` (the property test checks it).
"""

from __future__ import annotations

import math

from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario
from wavetele.common.schemes import register
from wavetele.common.schemes.shaping import ShapedWaveMaster, ShapedWaveSlave
from wavetele.common.waves import Impedance, Vec

__all__ = ["LcsGain"]


class LcsGain:
    """``f = min(f_max, √max(0, 1 − Ṫ))`` from the held sender tick's advance over a window (O(1))."""

    def __init__(self, dt: float, window_s: float, gain_max: float):
        self.n = max(1, round(window_s / dt))
        self.f2_max = gain_max * gain_max
        self.ticks: list[int] = [0] * self.n  # held sender tick at each of the last n receiver ticks
        self.i = 0
        self.started = False
        self.f = 1.0

    def rebase(self, rx: ReceivePort) -> None:
        """Pretend the new stream has been advancing at rate 1 (no history to judge it by)."""
        held = rx.held
        k = 0 if held is None else held.tick
        n = self.n
        for m in range(n):  # read m ticks from now (this tick: m = 0), the entry stands for n ticks before then
            self.ticks[(self.i + m) % n] = k + m - n
        self.started = held is not None

    def shape(self, rx: ReceivePort) -> Vec:
        k = rx.held.tick
        i = self.i
        rate = (k - self.ticks[i]) / self.n  # 1 − dT/dt
        self.ticks[i] = k
        self.i = i + 1 if i + 1 < self.n else 0
        f2 = rate if rate < self.f2_max else self.f2_max
        self.f = f = math.sqrt(f2) if f2 > 0.0 else 0.0
        return f * rx.w


def _gain(sc: Scenario) -> LcsGain:
    p = sc.control.schemes.lcs
    return LcsGain(sc.dt, p.rate_window_s, p.gain_max)


def _master(sc: Scenario, z: Impedance) -> ShapedWaveMaster:
    return ShapedWaveMaster(z, _gain(sc))


def _slave(sc: Scenario, z: Impedance) -> ShapedWaveSlave:
    return ShapedWaveSlave(sc, z, _gain(sc))


register("lcs", _master, _slave)
