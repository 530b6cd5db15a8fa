"""Extended metrics on synthetic series whose answers are known by construction."""

from __future__ import annotations

import numpy as np
import pytest
from wavetele.common.metrics_extended import EXTENDED_KEYS, extended_metrics
from wavetele.common.plant import Wall
from wavetele.common.scenario import Scenario

DT = 0.01


def _series(duration_s: float = 21.0, delay_s: float = 0.5) -> dict[str, np.ndarray]:
    """A quiet run: everything zero, the slave hearing the master from ``delay_s`` on."""
    t = np.arange(round(duration_s / DT)) * DT
    zero = np.zeros_like(t)
    heard = np.where(t >= delay_s, 1.0, -1.0)
    s = {
        "master.t": t,
        "master.ref": zero.copy(),
        "master.x": zero.copy(),
        "master.v": zero.copy(),
        "slave.x": zero.copy(),
        "net.fwd_delay": np.full_like(t, delay_s),
        "net.bwd_delay": np.full_like(t, delay_s),
        "slave.rx_seq": heard,
        "master.rx_seq": heard,
        "slave.f_env": zero.copy(),
        "master.f_feedback": zero.copy(),
        "slave.tau_locked": zero.copy(),
        "slave.tau_hat": zero.copy(),
        "slave.sigma": zero.copy(),
        "slave.delta": zero.copy(),
        "slave.correction": zero.copy(),
    }
    for side in ("master", "slave"):
        for name in ("e_in", "e_out", "e_remote"):
            s[f"{side}.{name}"] = zero.copy()
    return s


def _delayed(t: np.ndarray, x: np.ndarray, delay_s: float) -> np.ndarray:
    return np.interp(t - delay_s, t, x, left=x[0])


def test_every_key_is_returned_even_for_a_run_without_motion():
    m = extended_metrics(_series(), Scenario())
    assert set(m) == set(EXTENDED_KEYS)
    assert m["drift_each_m"] == [] and m["contact_fraction"] == 0.0 and m["force_error_rmse_n"] is None
    assert m["delay_id_first_lock_s"] is None and m["sigma_nonzero_fraction"] == 0.0


def test_aligned_error_statistics_see_through_the_delay():
    s = _series()
    t = s["master.t"]
    s["master.x"] = 0.05 * np.sin(t)
    s["slave.x"] = _delayed(t, s["master.x"], 0.5) - 0.002  # the slave lags by exactly T and sits 2 mm low
    m = extended_metrics(s, Scenario())
    assert m["error_mean_m"] == pytest.approx(0.002, abs=1e-9)
    assert m["error_max_m"] == pytest.approx(0.002, abs=1e-9)
    assert m["error_p95_m"] == pytest.approx(0.002, abs=1e-9)
    assert m["final_offset_m"] == pytest.approx(0.002, abs=1e-9)


def test_drift_is_the_error_at_the_end_of_each_settled_plateau():
    s = _series(duration_s=23.0)
    t = s["master.t"]
    ref = np.where((t >= 1.0) & (t < 11.0), 0.1, 0.0)
    ref[t >= 21.0] = 0.1  # a last plateau of 2 s: too short to settle, left out
    s["master.ref"] = ref
    s["master.x"] = ref.copy()
    lost = np.where(t < 11.5, 0.005, 0.015)  # position lost by the slave, growing after the second step
    s["slave.x"] = _delayed(t, ref, 0.5) - lost
    m = extended_metrics(s, Scenario())
    assert m["drift_each_m"] == pytest.approx([0.005, 0.015])
    assert m["drift_max_m"] == pytest.approx(0.015)
    assert m["drift_final_m"] == pytest.approx(0.015)
    assert m["drift_growth_m"] == pytest.approx(0.010)


def test_contact_force_error_compares_the_felt_force_with_the_delayed_contact_force():
    s = _series(duration_s=10.0)
    t = s["master.t"]
    s["slave.f_env"] = np.where((t >= 2.0) & (t < 4.0), -5.0, 0.0)  # the wall pushes the slave back with 5 N
    s["master.f_feedback"] = np.where((t >= 2.5) & (t < 4.5), 4.0, 0.0)  # felt one backward delay later, 1 N short
    sc = Scenario(environment=Wall())
    m = extended_metrics(s, sc)
    assert m["contact_fraction"] == pytest.approx(0.2)
    assert m["contact_force_mean_n"] == pytest.approx(5.0)
    assert m["force_error_mean_n"] == pytest.approx(-1.0)
    assert m["force_error_rmse_n"] == pytest.approx(1.0)
    assert m["force_error_rel"] == pytest.approx(0.2)


def test_port_energies_and_passivity_observers_report_their_minima():
    s = _series(duration_s=4.0)
    t = s["master.t"]
    s["master.e_in"] = 0.5 * t
    s["slave.e_out"] = np.clip(0.8 * (t - 1.0), 0.0, None)  # the slave port hands out more than the master put in
    s["master.e_remote"] = -np.clip(0.8 * (t - 1.5), 0.0, None)  # … which the master learns 0.5 s later
    s["slave.e_remote"] = 0.5 * np.clip(t - 0.5, 0.0, None)
    m = extended_metrics(s, Scenario())
    end = t[-1]
    assert m["master_port_energy_min_j"] == 0.0
    assert m["slave_port_energy_min_j"] == pytest.approx(-0.8 * (end - 1.0))
    assert m["master_observer_min_j"] == pytest.approx(min(0.0, 0.5 * end - 0.8 * (end - 1.5)))
    assert m["slave_observer_min_j"] == pytest.approx(min(0.0, 0.5 * (end - 0.5) - 0.8 * (end - 1.0)))


def test_identification_error_counts_from_the_first_lock():
    s = _series(duration_s=10.0)
    t = s["master.t"]
    s["slave.tau_locked"] = (t >= 2.0).astype(float)
    s["slave.tau_hat"] = np.where(t >= 2.0, 0.6, 0.0)  # 0.1 s above the true 0.5 s once locked
    m = extended_metrics(s, Scenario())
    assert m["delay_id_mae_s"] == pytest.approx(0.1)
    assert m["delay_id_p95_s"] == pytest.approx(0.1)
    assert m["delay_id_first_lock_s"] == pytest.approx(1.5)  # from the first packet at 0.5 s
    assert m["delay_id_locked_fraction"] == pytest.approx(8.0 / 9.5, abs=2e-3)


def test_sigma_shares_of_time_and_compensator_bounds():
    s = _series(duration_s=8.0)
    t = s["master.t"]
    s["slave.sigma"] = np.select([t < 2.0, t < 4.0], [-2.0, 1.0], 0.0)
    s["slave.delta"] = -0.3 * np.sin(t)
    s["slave.correction"] = 0.6 * np.sin(t) * (t < 2.0)
    m = extended_metrics(s, Scenario())
    assert m["sigma_negative_fraction"] == pytest.approx(0.25)
    assert m["sigma_positive_fraction"] == pytest.approx(0.25)
    assert m["sigma_nonzero_fraction"] == pytest.approx(0.5)
    assert m["sigma_abs_mean"] == pytest.approx(0.75)
    assert m["delta_max_abs"] == pytest.approx(0.3, abs=1e-3)
    assert m["correction_max_abs"] == pytest.approx(0.6, abs=1e-3)


def test_a_diverged_run_gives_numbers_or_none_never_an_exception():
    s = _series(duration_s=4.0)
    t = s["master.t"]
    s["slave.x"] = np.where(t > 3.0, np.inf, np.exp(t))
    s["slave.f_env"] = np.where(t > 1.0, -np.inf, 0.0)
    s["slave.delta"] = np.full_like(t, np.nan)
    m = extended_metrics(s, Scenario(environment=Wall()))
    assert m["delta_max_abs"] is None
    assert m["force_error_rmse_n"] is None
    assert m["error_max_m"] is not None  # the finite part of the run still counts
