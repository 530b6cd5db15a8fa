"""Delay profiles (scalar and numpy paths agree), traces and CSV series, σ schedule, plants."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wavetele.common.config import ConfigError
from wavetele.common.csvseries import read_series
from wavetele.common.delay_profiles import (
    Constant,
    Fluctuation,
    PiecewiseLinear,
    RandomWalk,
    Sine,
    Square,
    Step,
    StepSine,
    StepSquare,
    Trace,
    load_trace,
)
from wavetele.common.plant import FreeSpace, MassDamper, Operator, Wall, environment_force
from wavetele.common.sigma import SigmaSchedule, TrendFilter
from wavetele.common.signals import SineRef, SquareRef, StepRef

PROFILES = [
    Constant(1.25),
    Step(before_s=0.1, after_s=5.0, at_s=10.0),
    Sine(mean_s=5.5, amplitude_s=0.5, period_s=10.0),
    Square(low_s=5.0, high_s=6.0, period_s=10.0, duty=0.5),
    Square(low_s=0.1, high_s=0.3, period_s=0.7, duty=0.3),
    StepSine(),
    StepSquare(base_s=5.0, step_s=1.0, at_s=3.0, amplitude_s=1.0, period_s=20.0, duty=0.5),
    StepSquare(base_s=0.2, amplitude_s=0.1, period_s=0.3, duty=0.7),
    Fluctuation(low_s=5.0, high_s=6.0, period_s=8.0),
    RandomWalk(low_s=0.05, high_s=0.3, start_s=0.1, volatility_s=0.05, step_s=0.05),
    PiecewiseLinear(points=((0.0, 0.1), (10.0, 6.0), (12.0, 2.0))),
]
IDS = [f"{type(p).__name__}-{i}" for i, p in enumerate(PROFILES)]
GRID = np.concatenate([np.arange(0.0, 25.0, 0.001), np.random.default_rng(0).uniform(0, 200, 2000)])


@pytest.mark.parametrize("profile", PROFILES, ids=IDS)
def test_scalar_and_numpy_paths_agree(profile):
    """The simulator evaluates T(t) one float at a time; plots and truth series use arrays.
    BUG (Square, StepSquare): the scalar path tests ``t % p < d·p``, the array path
    ``mod(t, p)/p < d``; rounding differs at some edges (e.g. t = 8.61 s for P = 0.7 s, duty 0.3),
    where the two paths disagree by the full square-wave height. Use one comparison in both."""
    f = profile.build(5)
    arr = f(GRID)
    scalar = np.array([f(float(t)) for t in GRID])
    assert isinstance(f(1.5), float)
    np.testing.assert_array_equal(arr, scalar)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(range(len(PROFILES))), st.floats(0.0, 500.0))
def test_profiles_are_within_their_bound_and_non_negative(i, t):
    profile = PROFILES[i]
    d = profile.build(1)(t)
    assert 0.0 <= d <= profile.bound_s() + 1e-12


def test_random_walk_is_deterministic_in_any_query_order():
    cfg = RandomWalk()
    ts = np.random.default_rng(1).uniform(0, 400, 300)
    a = cfg.build(9)
    forward = [a(float(t)) for t in np.sort(ts)]
    b = cfg.build(9)
    backward = [b(float(t)) for t in np.sort(ts)[::-1]][::-1]
    assert forward == backward
    assert not np.array_equal(cfg.build(10)(ts), cfg.build(9)(ts))
    assert cfg.build(9)(0.0) == cfg.start_s


@pytest.mark.parametrize(
    ("cls", "kw"),
    [
        (Sine, {"mean_s": 0.2, "amplitude_s": 0.5}),
        (StepSine, {"base_s": 0.2, "amplitude_s": 0.5}),
        (Fluctuation, {"low_s": 2.0, "high_s": 1.0}),
        (RandomWalk, {"start_s": 1.0, "high_s": 0.5}),
        (PiecewiseLinear, {"points": ((1.0, 0.1), (1.0, 0.2))}),
        (PiecewiseLinear, {"points": ((0.0, -0.1),)}),
        (StepSquare, {"base_s": 1.0, "step_s": -2.0}),
    ],
)
def test_profiles_refuse_negative_or_inconsistent_delays(cls, kw):
    with pytest.raises(ValueError):
        cls(**kw)


def test_ping_trace_as_rtt_in_ms(tmp_path):
    p = tmp_path / "ping.dat"
    p.write_text("# rtt ms\n100\n200\nlost\n300\n", encoding="utf-8")
    tr = load_trace(p, column="rtt", split=0.5, interval_s=1.0, scale=0.001)
    np.testing.assert_allclose(tr.time_s, [0, 1, 2, 3])
    assert tr.delay_at(0.0) == pytest.approx(0.05)
    assert tr.delay_at(2.0) == pytest.approx(0.125)  # lost sample skipped: between 0.1 and 0.15
    assert tr.lost_at(2.5) and not tr.lost_at(3.2)
    assert tr.delay_at(4.0 + 1.0) == pytest.approx(tr.delay_at(1.0))  # loops with period 4 s
    prof = Trace(path=str(p), column="rtt", scale=0.001)
    assert prof.bound_s() == pytest.approx(0.15)
    f = prof.build()
    np.testing.assert_allclose(f(np.array([0.0, 1.0])), [0.05, 0.1])


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("time_s,delay_s\n0,0.1\n0,0.2\n", "line 3"),  # time does not increase
        ("0,0.1\n1,abc\n", "line 2"),
        ("0,0.1\nx,0.2\n", "line 2"),
        ("0,0.1\n1,inf\n", "line 2"),
        ("0,0.1,3\n", "line 1"),
        ("lost\nlost\n", "no usable samples"),
        ("# only a comment\n", "no usable samples"),
    ],
)
def test_csv_errors_name_file_and_line(tmp_path, text, where):
    p = tmp_path / "d.csv"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        read_series(p)
    assert str(p) in str(info.value) and where in str(info.value)


def test_csv_header_comments_separators_and_missing(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("time_s;delay_s\n0;0.1 # first\n\n1\t-\n2,0.3\n", encoding="utf-8")
    t, v, missing = read_series(p, scale=2.0)
    np.testing.assert_array_equal(t, [0, 1, 2])
    np.testing.assert_array_equal(missing, [False, True, False])
    assert v[0] == pytest.approx(0.2) and math.isnan(v[1])


def test_negative_trace_delay_refused(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("0,0.1\n1,-0.2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="sample 2"):
        load_trace(p)


# --- σ schedule -------------------------------------------------------------------------------


def _schedule(**kw) -> SigmaSchedule:
    base = dict(
        levels_s=(0.0, 10.0),
        rising=(-1.0, -3.0),
        falling=(0.5, 1.5),
        steady=(-0.5, -0.5),
        trend_threshold=0.05,
        sigma_min=-2.0,
        sigma_max=1.0,
    )
    base.update(kw)
    return SigmaSchedule(**base)


def test_sigma_schedule_rows_interpolation_and_clamps():
    s = _schedule()
    assert s.sigma(5.0, 0.1) == pytest.approx(-2.0)  # rising: −2 interpolated (clamp is −2)
    assert s.sigma(2.5, 0.1) == pytest.approx(-1.5)
    assert s.sigma(5.0, -0.1) == pytest.approx(1.0)  # falling, 1.0, at the clamp
    assert s.sigma(0.0, -0.1) == pytest.approx(0.5)
    assert s.sigma(5.0, 0.0) == pytest.approx(-0.5)
    assert s.sigma(-3.0, 0.1) == pytest.approx(-1.0)  # held outside the levels
    assert s.sigma(30.0, 0.0) == pytest.approx(-0.5)


def test_default_schedule_loads_and_is_never_positive_while_rising():
    s = SigmaSchedule.load("default")
    for tau in np.linspace(0, 12, 25):
        assert s.sigma(float(tau), 1.0) <= 0.0  # the paper: σ negative while the delay grows
        assert math.isfinite(s.sigma(float(tau), -1.0))


def _table(**kw) -> dict:
    base = {
        "levels_s": [0.0],
        "rising": [0],
        "falling": [0],
        "steady": [0],
        "trend_threshold": 0.1,
        "sigma_min": -1,
        "sigma_max": 1,
    }
    return {**base, **kw}


@pytest.mark.parametrize(
    "text",
    [
        "not json",
        json.dumps({"levels_s": [0.0]}),
        json.dumps(_table(levels_s=[1.0, 0.0], rising=[0, 0], falling=[0, 0], steady=[0, 0])),  # levels decrease
        json.dumps(_table(sigma_min=1, sigma_max=-1)),
    ],
)
def test_bad_sigma_schedules_are_config_errors(tmp_path, text):
    p = tmp_path / "s.json"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError):
        SigmaSchedule.load(str(p))


def test_non_finite_sigma_schedule_is_a_config_error(tmp_path):
    """BUG: ``json.loads`` accepts NaN/Infinity; a NaN in a row loads, σ becomes NaN, and NaN passes
    ``clip_norm`` (every comparison is false), so the slave's wave and then its state turn NaN."""
    p = tmp_path / "s.json"
    p.write_text(
        '{"levels_s": [0.0, 10.0], "rising": [NaN, -2.0], "falling": [-2.0, -2.0], "steady": [-2.0, -2.0],'
        ' "trend_threshold": 0.05, "sigma_min": -20.0, "sigma_max": 5.0}',
        encoding="utf-8",
    )
    with pytest.raises(ConfigError):
        SigmaSchedule.load(str(p))


def test_trend_filter_measures_the_slope():
    tf = TrendFilter(1.0)
    assert tf.step(0.0, 1.0) == 0.0  # not enough history yet
    rates = [tf.step(0.1 * k, 1.0 + 0.03 * k) for k in range(1, 40)]
    assert rates[-1] == pytest.approx(0.3)
    assert len(tf.history) <= 12  # only the horizon is kept


# --- plants and references -------------------------------------------------------------------


def test_mass_damper_reaches_terminal_velocity():
    p = MassDamper(2.0, 4.0, 1)
    for _ in range(20000):
        p.step(8.0, 0.001)
    assert p.v == pytest.approx(2.0, rel=1e-6)


def test_wall_only_pushes():
    w = Wall(position_m=0.05, stiffness_n_m=1000.0, damping_ns_m=10.0)
    assert environment_force(w, 0.04, 1.0) == 0.0
    assert environment_force(w, 0.06, 0.0) == pytest.approx(-10.0)
    assert environment_force(w, 0.0501, -5.0) == 0.0  # leaving fast: would pull, so no force
    f = environment_force(Wall(position_m=0.0, axis=1), np.array([1.0, 0.01]), np.zeros(2))
    assert f[0] == 0.0 and f[1] < 0
    np.testing.assert_array_equal(environment_force(FreeSpace(), np.ones(3), np.ones(3)), np.zeros(3))


def test_operator_force_is_clipped_and_pulls_toward_the_reference():
    op = Operator(StepRef(at_s=0.0, after_m=1.0).build(), kp=100.0, kd=1.0, force_limit=5.0, dof=2)
    r, f = op.act(1.0, np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(r, [1.0, 1.0])
    np.testing.assert_array_equal(f, [5.0, 5.0])


def test_reference_shapes():
    sq = SquareRef(low_m=0.0, high_m=0.1, period_s=4.0, start_s=1.0).build()
    assert [sq(t) for t in (0.5, 1.0, 2.9, 3.0, 5.0)] == [0.0, 0.1, 0.1, 0.0, 0.1]
    sn = SineRef(offset_m=0.2, amplitude_m=0.1, period_s=4.0, start_s=1.0).build()
    assert sn(0.5) == 0.2 and sn(2.0) == pytest.approx(0.3)
