"""The person-like operator (minimum-jerk reaches with dwell) and the moving-window identification metric."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from wavetele.common.config import ConfigError, replace_path
from wavetele.common.metrics_extended import MOVING_SPEED_M_S, extended_metrics, moving_windows
from wavetele.common.plant import Operator
from wavetele.common.scenario import Scenario, load_scenario, scenario_from_dict
from wavetele.common.signals import MinJerkRef, build_reference

from wavetele.sim.lockstep import simulate

CFG = MinJerkRef()  # the defaults: targets 0–0.1 m, reaches 0.6–1.5 s, dwells 0.2–2 s


def _sample(ref: MinJerkRef, duration_s: float, dt: float, joint: int = 0) -> tuple[np.ndarray, np.ndarray]:
    f = ref.build(joint)
    t = np.arange(round(duration_s / dt)) * dt
    return t, np.array([f(x) for x in t])


def _plateaus(x: np.ndarray) -> list[tuple[int, int]]:
    """[first, last] tick of every run of equal samples."""
    still = np.diff(x) == 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_same_seed_same_trajectory_in_any_query_order():
    t, x = _sample(CFG, 60.0, 1e-3)
    g = CFG.build()
    backwards = np.array([g(v) for v in t[::-1]])[::-1]
    assert np.array_equal(x, backwards)
    assert np.array_equal(x, _sample(MinJerkRef(), 60.0, 1e-3)[1])
    assert not np.array_equal(x, _sample(MinJerkRef(seed=1), 60.0, 1e-3)[1])


def test_position_velocity_acceleration_continuous_and_jerk_bounded():
    """A third difference / dt³ stays under the minimum-jerk bound 60·D/T³ only if x, ẋ and ẍ never jump."""
    dt = 1e-4
    _, x = _sample(CFG, 40.0, dt)
    span = CFG.high_m - CFG.low_m
    v, a, j = (np.diff(x, k) / dt**k for k in (1, 2, 3))
    assert np.max(np.abs(v)) <= 1.875 * span / CFG.reach_min_s * 1.001
    assert np.max(np.abs(a)) <= 5.78 * span / CFG.reach_min_s**2 * 1.001
    assert np.max(np.abs(j)) <= 60.0 * span / CFG.reach_min_s**3 * 1.001
    assert np.max(np.abs(v)) > 0.01  # it does move


@pytest.mark.parametrize("seed", [0, 7])
def test_velocity_spectrum_is_band_limited(seed):
    dt = 1e-3
    _, x = _sample(MinJerkRef(seed=seed), 300.0, dt)
    power = np.abs(np.fft.rfft(np.diff(x) / dt)) ** 2
    f = np.fft.rfftfreq(len(x) - 1, dt)
    assert CFG.bandwidth_hz() == pytest.approx(2.15 / 0.6)
    assert power[f > CFG.bandwidth_hz()].sum() / power.sum() < 1e-3
    assert power[f > 2 * CFG.bandwidth_hz()].sum() / power.sum() < 1e-5


def test_targets_in_range_reaches_and_dwells_honoured():
    dt = 1e-3
    ref = MinJerkRef(low_m=-0.05, high_m=0.05, start_m=0.0, start_s=0.5, min_step_m=0.03, seed=3)
    _, x = _sample(ref, 120.0, dt)
    runs = _plateaus(x)
    assert runs[0][0] == 0 and runs[0][1] == 500  # held at start_m until start_s
    inner = runs[1:-1]  # the last plateau is cut by the end of the sampled span
    assert len(inner) > 30
    levels = np.array([x[a] for a, _ in inner])
    assert np.all((levels >= ref.low_m) & (levels <= ref.high_m))
    assert np.min(np.abs(np.diff(np.concatenate([[ref.start_m], levels])))) >= ref.min_step_m - 1e-12
    dwell = np.array([(b - a) * dt for a, b in inner])
    assert np.all(dwell >= ref.dwell_min_s - 2 * dt) and np.all(dwell <= ref.dwell_max_s + 2 * dt)
    reach = np.array([(a2 - b1) * dt for (_, b1), (a2, _) in itertools.pairwise(runs)])
    assert np.all(reach >= ref.reach_min_s - 2 * dt) and np.all(reach <= ref.reach_max_s + 2 * dt)


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("high_m", -0.1, "high_m -0.1 must exceed low_m 0.0"),
        ("reach_min_s", 2.0, "reach_max_s 1.5 is below reach_min_s 2.0"),
        ("dwell_max_s", 0.1, "dwell_max_s 0.1 is below dwell_min_s 0.2"),
        ("min_step_m", 0.06, "min_step_m 0.06 exceeds half the target range"),
        ("reach_min_s", 0.0, "reach_min_s"),
        ("joints", "each", "'own'"),
    ],
)
def test_bad_parameters_are_clear_errors(key, value, needle):
    data = {"operator": {"reference": {"kind": "min-jerk", key: value}}}
    with pytest.raises(ConfigError, match=r"operator\.reference") as info:
        scenario_from_dict(data)
    assert needle in str(info.value)


def test_each_joint_its_own_stream_and_joint_zero_is_the_one_dof_trajectory():
    one = build_reference(CFG, 1)
    three = build_reference(CFG, 3)
    same = build_reference(MinJerkRef(joints="same"), 3)
    t = np.arange(0.0, 30.0, 0.01)
    r1 = np.array([one(v) for v in t])
    r3 = np.array([three(v) for v in t])
    assert isinstance(one(5.0), float) and isinstance(same(5.0), float)
    assert np.array_equal(r3[:, 0], r1)
    assert not np.array_equal(r3[:, 1], r1) and not np.array_equal(r3[:, 2], r3[:, 1])
    op = Operator(three, 50.0, 2.0, 20.0, 3)
    r, _ = op.act(5.0, np.zeros(3), np.zeros(3))
    assert np.array_equal(r, three(5.0))


def _id_series(t: np.ndarray, v: np.ndarray, delay_s: float, err: np.ndarray) -> dict[str, np.ndarray]:
    zero = np.zeros_like(t)
    s = {
        "master.t": t,
        "master.ref": zero,
        "master.x": zero,
        "master.v": v,
        "slave.x": zero,
        "net.fwd_delay": np.full_like(t, delay_s),
        "net.bwd_delay": np.full_like(t, delay_s),
        "slave.rx_seq": np.where(t >= delay_s, 1.0, -1.0),
        "master.rx_seq": np.where(t >= delay_s, 1.0, -1.0),
        "slave.f_env": zero,
        "master.f_feedback": zero,
        "slave.tau_locked": np.where(t >= 2.0, 1.0, 0.0),
        "slave.tau_hat": delay_s + err,
        "slave.sigma": zero,
        "slave.delta": zero,
        "slave.correction": zero,
    }
    for side in ("master", "slave"):
        for name in ("e_in", "e_out", "e_remote"):
            s[f"{side}.{name}"] = zero
    return s


def test_moving_windows_follow_the_motion_through_the_delay_and_the_window():
    """Motion sent over [10, 11) s, delay 1 s, window 2 s: windows at 11 ≤ t < 14 s contain it."""
    dt = 0.01
    t = np.arange(0, 20.0, dt)
    v = np.where((t >= 10.0 - 1e-9) & (t < 11.0 - 1e-9), 0.05, 0.0)
    moving = moving_windows(t, v, np.full_like(t, 1.0), 2.0)
    assert np.array_equal(t[moving], t[(t >= 11.0 - 1e-9) & (t < 14.0 - 1e-9)])
    assert not np.any(moving_windows(t, np.full_like(t, MOVING_SPEED_M_S * 0.99), np.full_like(t, 1.0), 2.0))


def test_identification_rmse_split_into_moving_and_still():
    dt = 0.01
    t = np.arange(0, 20.0, dt)
    v = np.where((t >= 10.0 - 1e-9) & (t < 11.0 - 1e-9), 0.05, 0.0)
    moving = (t >= 11.0 - 1e-9) & (t < 14.0 - 1e-9)
    err = np.where(moving, 0.1, 0.5)  # good while the window sees motion, off while it does not
    sc = replace_path(Scenario(), "identification.window_s", 2.0)
    m = extended_metrics(_id_series(t, v, 1.0, err), sc)
    assert m["delay_id_rmse_moving_s"] == pytest.approx(0.1)
    assert m["delay_id_rmse_still_s"] == pytest.approx(0.5)
    assert m["delay_id_moving_fraction"] == pytest.approx(300 / 1800)  # ticks from the first lock at 2 s
    nobody_moves = extended_metrics(_id_series(t, np.zeros_like(t), 1.0, err), sc)
    assert nobody_moves["delay_id_rmse_moving_s"] is None and nobody_moves["delay_id_moving_fraction"] == 0.0


def test_the_person_scenario_runs_with_a_min_jerk_operator_and_reports_both_rmses():
    sc = load_scenario("paper-fig9-person")
    assert isinstance(sc.operator.reference, MinJerkRef)
    assert sc.network == load_scenario("paper-fig9").network  # Fig. 9's delay, unchanged
    short = replace_path(sc, "run.duration_s", 12.0)
    s = simulate(short).series
    f = sc.operator.reference.build()
    assert np.array_equal(s["master.ref"], [f(x) for x in s["master.t"]])
    m = extended_metrics(s, short)
    assert m["delay_id_moving_fraction"] is not None and 0.0 < m["delay_id_moving_fraction"] <= 1.0
    assert m["delay_id_rmse_moving_s"] is not None


def test_a_two_joint_run_gives_each_joint_its_own_reach_and_keeps_joint_zero():
    sc = replace_path(replace_path(load_scenario("paper-fig9-person"), "run.duration_s", 6.0), "run.dof", 2)
    s = simulate(sc).series
    f = sc.operator.reference.build()
    assert np.array_equal(s["master.ref.0"], [f(x) for x in s["master.t"]])
    assert not np.array_equal(s["master.ref.1"], s["master.ref.0"])
    assert np.all(np.isfinite(s["master.x.1"])) and np.max(np.abs(s["master.x.1"])) > 0.01
