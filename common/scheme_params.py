"""Parameters of the control schemes beyond the paper's (``[control.schemes.*]`` in a scenario).

One frozen dataclass per scheme; each scheme module reads only its own table. The
equations and sources are in the scheme modules (``lcs.py``, ``energy_monitor.py``,
``tdpa.py``, ``pd_delay.py``, ``probe.py``). This module imports nothing from the
schemes, so ``common.scenario`` can embed it.
"""

from __future__ import annotations

from dataclasses import dataclass

from wavetele.common.config import param

__all__ = ["EnergyMonitorParams", "LcsParams", "PdDelayParams", "ProbeParams", "SchemeParams", "TdpaParams"]


@dataclass(frozen=True)
class LcsParams:
    """Lozano–Chopra–Spong gain f on the received wave, f² ≤ 1 − dT/dt (mode ``lcs``)."""

    rate_window_s: float = param(
        0.05,
        "Window over which 1 − dT/dt is measured, as the advance of the held packet's sender tick per receiver tick (a moving average: quantisation noise ≤ Δt/window).",
        unit="s",
        gt=0.0,
        le=10.0,
    )
    gain_max: float = param(
        1.0, "Largest f. 1 = never amplify (a falling delay would allow f > 1 but also amplifies the burst it causes).", gt=0.0
    )


@dataclass(frozen=True)
class EnergyMonitorParams:
    """Yokokohji–Imaida–Yoshikawa energy-balance monitoring of the received wave (mode ``energy-monitor``)."""

    reserve_j: float = param(
        0.005, "The bound: wave energy passed on may exceed the energy sent by at most this much.", unit="J", ge=0.0
    )
    refund_s: float = param(
        0.5, "Time constant over which wave energy held back (or lost in transit) is given back.", unit="s", gt=0.0
    )
    gain_max: float = param(1.5, "Largest gain on the received wave while giving energy back.", ge=1.0)


@dataclass(frozen=True)
class TdpaParams:
    """Two-port Time Domain Passivity Approach on a position–position channel (mode ``tdpa``)."""

    kp_n_m: float = param(10.0, "Stiffness K of the master's spring to the delayed slave position.", unit="N/m", gt=0.0)
    min_speed_m_s: float = param(
        1e-3,
        "Guard of the master's damper β = −W/(ΔT·|v|²): below this speed the force is scaled down instead (no huge β).",
        unit="m/s",
        gt=0.0,
    )
    initial_energy_j: float = param(
        0.02,
        "E₀: energy each observer starts with (eq. 3's E_store(0)); bridges the delay until the other side pays.",
        unit="J",
        ge=0.0,
    )
    drift_gain_1_s: float = param(
        2.0,
        "Slave position drift compensation: the commanded velocity adds gain·(x_m(t−T) − x_d), passed only if passive.",
        unit="1/s",
        ge=0.0,
    )


@dataclass(frozen=True)
class PdDelayParams:
    """Nuño–Basañez–Ortega P+d coupling of delayed positions (mode ``pd-delay``)."""

    kp_n_m: float = param(
        10.0, "Coupling stiffness K on both sides (spring to the other side's delayed position).", unit="N/m", gt=0.0
    )
    delay_bound_s: float = param(
        6.0, "Upper bound T̄ of the one-way delay in each direction; the damping is chosen from it.", unit="s", gt=0.0
    )
    margin: float = param(1.2, "Factor by which the damping product exceeds the stability condition.", ge=1.0)
    damping_ratio: float = param(1.0, "B_master / B_slave (the product is fixed by the condition).", gt=0.0)


@dataclass(frozen=True)
class ProbeParams:
    """A small probe dither added to the master's transmitted wave, for delay identification."""

    amplitude: float = param(0.0, "Dither amplitude (wave units, √W); 0 = off. Only for wave-variable modes.", ge=0.0, le=10.0)
    chip_s: float = param(0.02, "Duration of one chip of the pseudo-random sequence.", unit="s", gt=0.0, le=1.0)


@dataclass(frozen=True)
class SchemeParams:
    """Per-scheme parameter tables."""

    lcs: LcsParams = param(default_factory=LcsParams, doc="Mode lcs.")
    energy_monitor: EnergyMonitorParams = param(default_factory=EnergyMonitorParams, doc="Mode energy-monitor.")
    tdpa: TdpaParams = param(default_factory=TdpaParams, doc="Mode tdpa.")
    pd_delay: PdDelayParams = param(default_factory=PdDelayParams, doc="Mode pd-delay.")
    probe: ProbeParams = param(default_factory=ProbeParams, doc="Probe dither for identification (wave-variable modes).")
