"""The probe dither: bounded integral, its energy counted at the port, wave modes only, free when off."""

from __future__ import annotations

import numpy as np
import pytest
from wavetele.common.config import ConfigError
from wavetele.common.control import WaveMaster
from wavetele.common.schemes import make_master_coupler
from wavetele.common.schemes.probe import Dither, ProbedMaster
from wavetele.common.waves import impedance
from wavetele.master.station import MasterStation


def test_dither_is_three_level_zero_mean_and_never_drifts():
    d = Dither(0.05, 20, seed=4)
    x = np.array([d.next() for _ in range(200_000)])
    assert set(np.round(np.unique(x), 12)) <= {-0.05, 0.0, 0.05}
    integral = np.cumsum(x) * 0.001
    assert np.max(np.abs(integral)) <= 0.05 * 0.02 + 1e-12  # telescopes: |Σd·Δt| ≤ a·chip
    assert abs(float(np.mean(x))) < 1e-3
    chips = x[::20]
    rho1 = np.corrcoef(chips[:-1], chips[1:])[0, 1]
    assert rho1 == pytest.approx(-0.5, abs=0.02)  # the differenced PRBS: −½ one chip away, a sharp peak


def test_amplitude_zero_builds_the_modes_own_coupler(scenario):
    sc = scenario("paper-fig9")
    assert type(make_master_coupler(sc, impedance(sc.control.b))) is WaveMaster


def test_probe_energy_is_the_masters_input(scenario):
    """P_in = ½|u + d|² − ½|v_used|²: the port's eq. 5 with what is actually sent."""
    sc = scenario("paper-fig9", "control.schemes.probe.amplitude=0.05", "control.mode='wave'")
    st = MasterStation(sc)
    assert isinstance(st.coupler, ProbedMaster)
    for j in range(300):
        p = st.step(j, [])
        u, v = p.w, st.coupler.w_used
        assert st.coupler.power_in == pytest.approx(0.5 * u * u - 0.5 * v * v, abs=1e-12)


@pytest.mark.parametrize("mode", ["power", "tdpa", "pd-delay"])
def test_probe_refused_where_w_is_not_a_wave(scenario, mode):
    sc = scenario("paper-fig9", "control.schemes.probe.amplitude=0.05", f"control.mode='{mode}'")
    with pytest.raises(ConfigError, match="probe"):
        MasterStation(sc)
