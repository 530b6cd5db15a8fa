"""Typed TOML configuration and the scenario format: every error names file, key, value, allowed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from wavetele.common.config import ConfigError, load, load_toml, param, reference_rows, replace_path, to_dict
from wavetele.common.scenario import MODES, Scenario, load_scenario, reference_table, scenario_from_dict, shipped_scenarios
from wavetele.common.waves import impedance
from wavetele.master.station import MasterStation
from wavetele.slave.station import SlaveStation

from wavetele.sim.lockstep import simulate


def write(tmp_path: Path, text: str, name: str = "sc.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def load_error(tmp_path: Path, text: str) -> str:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert str(p) in msg, "the message names the file"
    return msg


@pytest.mark.parametrize(
    ("text", "must_name"),
    [
        # unknown keys: the key path and the allowed keys
        ("[run]\nduraton_s = 5\n", ["run.duraton_s", "duration_s", "rate_hz"]),
        ("[bogus]\nx = 1\n", ["bogus", "run", "control"]),
        ("[network.forward]\nlag = 1\n", ["network.forward.lag", "delay"]),
        # out of range: key, value and bound
        ("[run]\nduration_s = -1.0\n", ["run.duration_s", "-1.0", "> 0"]),
        ("[run]\nrate_hz = 5.0\n", ["run.rate_hz", "5.0", ">= 10"]),
        ("[run]\ndof = 0\n", ["run.dof", "0", ">= 1"]),
        ("[slave]\nmass_kg = 0.0\n", ["slave.mass_kg", "0.0", "> 0"]),
        ("[network.forward.loss]\nkind = 'bernoulli'\np = 1.5\n", ["network.forward.loss.p", "1.5", "<= 1"]),
        # wrong types
        ("[run]\nduration_s = 'long'\n", ["run.duration_s", "'long'", "number"]),
        ("[run]\ndof = 1.5\n", ["run.dof", "1.5", "integer"]),
        ("[run]\nduration_s = true\n", ["run.duration_s", "True", "number"]),
        ("[control]\nimpedance_matching = 1\n", ["control.impedance_matching", "1", "true or false"]),
        ("[run]\nname = 3\n", ["run.name", "3", "string"]),
        ("run = 3\n", ["run", "3", "table"]),
        ("[control]\nb = 'x'\n", ["control.b", "'x'"]),
        ("[run]\nduration_s = inf\n", ["run.duration_s", "inf", "finite"]),
        # bad kind / literal names: value and the choices
        ("[control]\nmode = 'waves'\n", ["control.mode", "'waves'", *[repr(m) for m in MODES]]),
        ("[network.forward.delay]\nkind = 'ramp'\n", ["network.forward.delay.kind", "'ramp'", "'constant'", "'step+square'"]),
        ("[operator.reference]\nkind = 'triangle'\n", ["operator.reference.kind", "'triangle'", "'square'", "'sine'"]),
        ("[environment]\nkind = 'glass'\n", ["environment.kind", "'glass'", "'wall'", "'free'"]),
        ("[identification]\nestimator = 'magic'\n", ["identification.estimator", "'magic'", "'correlation'", "'gcc-phat'"]),
        # cross-field checks in __post_init__
        ("[network.forward.delay]\nkind = 'sine'\nmean_s = 1.0\namplitude_s = 2.0\n", ["network.forward.delay", "amplitude_s"]),
        ("[identification]\nlag_min_s = 3.0\nlag_max_s = 2.0\n", ["identification", "lag_max_s", "lag_min_s"]),
        ("[run]\ndof = 2\n[control]\nb = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n", ["b", "dof"]),
    ],
)
def test_config_errors_name_file_key_value_and_allowed(tmp_path, text, must_name):
    msg = load_error(tmp_path, text)
    for piece in must_name:
        assert piece in msg, f"{piece!r} missing from {msg!r}"


@pytest.mark.parametrize(
    "matrix",
    [
        "[[1.0, 2.0], [2.0, 1.0]]",  # indefinite
        "[[1.0, 0.5], [0.0, 1.0]]",  # not symmetric
        "[[1.0, 0.0], [0.0, 0.0]]",  # singular
        "[[1.0, 0.0], [0.0, -1.0]]",
    ],
)
def test_non_spd_b_matrix_refused(tmp_path, matrix):
    msg = load_error(tmp_path, f"[run]\ndof = 2\n[control]\nb = {matrix}\n")
    assert "b" in msg and "positive definite" in msg
    assert matrix.replace("[", "(").replace("]", ")").split(",")[0] in msg  # the value is quoted


def test_ragged_b_matrix_refused(tmp_path):
    msg = load_error(tmp_path, "[run]\ndof = 2\n[control]\nb = [[1.0, 0.0], [0.0]]\n")
    assert "control" in msg


def test_nearly_symmetric_b_accepted_by_the_loader_must_build_stations():
    """BUG: ``ControlSection`` checks symmetry with ``np.allclose`` (rtol 1e-5) but ``MatrixImpedance``
    with 1e-12, so a matrix off by 1e-6 loads fine and then the stations raise a bare ValueError.
    The loader and the impedance must agree (refuse with a ConfigError, or symmetrise)."""
    data = {"run": {"dof": 2}, "control": {"mode": "wave", "b": [[10.0, 1.000001], [1.0, 10.0]]}}
    try:
        sc = scenario_from_dict(data)
    except ConfigError:
        return  # refused at load time: fine
    impedance(sc.control.b, sc.run.dof)
    MasterStation(sc)
    SlaveStation(sc)


def test_one_by_one_b_matrix_for_one_dof_runs():
    """BUG (see test_unit_waves): ``b = [[10.0]]`` with dof = 1 loads, then the first tick raises."""
    sc = scenario_from_dict({"run": {"dof": 1, "duration_s": 0.05}, "control": {"mode": "wave", "b": [[10.0]]}})
    m, s = MasterStation(sc), SlaveStation(sc)
    p = m.step(0, [])
    s.step(1, [p])
    m.step(1, [])


def test_huge_integer_for_a_float_key_is_a_config_error(tmp_path):
    """BUG: TOML integers are unbounded in ``tomllib``; ``math.isfinite(10**400)`` raises
    OverflowError in ``config._convert`` instead of a ConfigError naming the key."""
    msg = load_error(tmp_path, "[run]\nduration_s = " + "9" * 400 + "\n")
    assert "run.duration_s" in msg


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "absent.toml")
    p = write(tmp_path, "[run\nx=1")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_scenario(p)
    assert str(p) in str(info.value)


def test_defaults_load_and_round_trip(tmp_path):
    sc = load_scenario(write(tmp_path, ""))
    assert sc == Scenario()
    again = scenario_from_dict(to_dict(sc))
    assert again == sc


def test_matrix_b_loads_as_tuple_and_round_trips():
    sc = scenario_from_dict({"run": {"dof": 2}, "control": {"b": [[10.0, 1.0], [1.0, 5.0]]}})
    assert sc.control.b == ((10.0, 1.0), (1.0, 5.0))
    assert scenario_from_dict(sc.to_dict()) == sc
    assert impedance(sc.control.b, 2).dof == 2


def test_relative_paths_resolve_against_the_scenario_file(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "ref.csv").write_text("time_s,position_m\n0,0\n1,0.1\n", encoding="utf-8")
    sc = load_scenario(write(sub, "[operator.reference]\nkind = 'csv'\npath = 'ref.csv'\n"))
    assert Path(sc.operator.reference.path) == (sub / "ref.csv").resolve()


def test_replace_path_validates():
    sc = Scenario()
    assert replace_path(sc, "run.duration_s", 3.0).run.duration_s == 3.0
    with pytest.raises(ConfigError, match=r"run\.duration_s"):
        replace_path(sc, "run.duration_s", -3.0)
    with pytest.raises(ConfigError, match=r"run\.nope"):
        replace_path(sc, "run.nope", 1)


def test_with_mode_checks_the_name():
    assert Scenario().with_mode("wave").control.mode == "wave"
    with pytest.raises(ConfigError, match="'wavy'"):
        Scenario().with_mode("wavy")


def test_n_ticks_and_dt():
    sc = scenario_from_dict({"run": {"duration_s": 1.0, "rate_hz": 1000.0}})
    assert sc.n_ticks == 1000 and sc.dt == pytest.approx(1e-3)
    sc = scenario_from_dict({"run": {"duration_s": 0.0015, "rate_hz": 1000.0}})
    assert sc.n_ticks == 2


def test_reference_table_documents_every_key():
    table = reference_table()
    for key in ("run.duration_s", "control.b", "control.correction_limit", "identification.window_s", "slave.kp_n_m"):
        assert f"`{key}`" in table
    rows = reference_rows(Scenario)
    assert all(doc for key, _tp, _unit, _default, doc in rows if not key.endswith("kind")), "every key has a doc"


@dataclasses.dataclass(frozen=True)
class _Small:
    x: float = param(1.0, "x", ge=0.0, le=2.0)
    n: tuple[float, ...] = param((1.0,), "values", gt=0.0)


def test_bounds_apply_to_every_list_element():
    assert load(_Small, {"n": [1.0, 2.0]}).n == (1.0, 2.0)
    with pytest.raises(ConfigError, match=r"n: .*-1.0.*> 0"):
        load(_Small, {"n": [1.0, -1.0]}, source="s")
    with pytest.raises(ConfigError, match=r"x: 2.5 is out of range: must be <= 2.0"):
        load(_Small, {"x": 2.5}, source="s")


def test_load_toml_table(tmp_path):
    p = write(tmp_path, "[small]\nx = 0.5\n")
    assert load_toml(_Small, p, "small").x == 0.5
    with pytest.raises(ConfigError, match=r"small.x"):
        load_toml(_Small, write(tmp_path, "[small]\nx = 5\n", "b.toml"), "small")


def test_shipped_scenarios_all_load_and_run_briefly():
    names = shipped_scenarios()
    for name in names:
        sc = load_scenario(name)
        assert isinstance(sc, Scenario)
        assert sc.run.name and sc.run.description, f"{name}: every shipped scenario says what it shows"
        short = replace_path(sc, "run.duration_s", 0.3)
        s = simulate(short).series
        assert all(np.all(np.isfinite(v)) for v in s.values()), name
