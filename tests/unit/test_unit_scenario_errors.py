"""Scenario errors all at once (file, line, key, value, what is allowed, did you mean) and the editors' JSON Schema."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest
from wavetele.common.config import ConfigError, ConfigErrors
from wavetele.common.config_schema import scenario_json_schema
from wavetele.common.scenario import load_scenario, shipped_path, shipped_scenarios

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = ROOT / "docs" / "scenario.schema.json"
THREE = """\
[run]
name = "three"
duraton_s = 5.0

[control]
mode = "wave-integal"

[slave]
mass_kg = -1.0

[network.forward.delay]
kind = "step"
at_s = 2.0
"""


def test_three_mistakes_are_three_errors_with_lines(tmp_path):
    p = tmp_path / "three.toml"
    p.write_text(THREE, encoding="utf-8")
    with pytest.raises(ConfigErrors) as info:
        load_scenario(p)
    errors = info.value.errors
    assert [(e.line, e.where) for e in errors] == [(3, "run.duraton_s"), (6, "control.mode"), (9, "slave.mass_kg")]
    assert "unknown key (= 5.0)" in errors[0].message and "did you mean 'duration_s'?" in errors[0].message
    assert (
        "'wave-integal' is not allowed; choose one of 'power'" in errors[1].message
        and "did you mean 'wave-integral'?" in errors[1].message
    )
    assert "-1.0 is out of range: must be > 0.0" in errors[2].message
    text = str(info.value)
    assert text.startswith(f"3 errors in {p}:") and f"{p}:6: control.mode:" in text


def test_errors_inside_kind_variants_and_missing_tables_get_lines(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(
        '[network.forward.delay]\nkind = "stpe"\n\n[network.backward.delay]\nkind = "sine"\nmean_s = 1.0\namplitude_s = 2.0\n',
        encoding="utf-8",
    )
    with pytest.raises(ConfigErrors) as info:
        load_scenario(p)
    errors = info.value.errors
    assert [(e.line, e.where) for e in errors] == [(2, "network.forward.delay.kind"), (4, "network.backward.delay")]
    assert "did you mean 'step'?" in errors[0].message and "amplitude_s 2.0 exceeds mean_s 1.0" in errors[1].message


def test_one_error_reads_as_before_with_its_line(tmp_path):
    p = tmp_path / "one.toml"
    p.write_text("[run]\n\nrate_hz = 5.0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"one.toml:3: run.rate_hz: 5.0 is out of range: must be >= 10.0$"):
        load_scenario(p)


def test_a_misspelled_shipped_name_lists_and_suggests_names(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_scenario("paper-fig99")
    msg = str(info.value)
    assert "no shipped scenario of that name" in msg and "did you mean 'paper-fig9'?" in msg
    assert all(name in msg for name in shipped_scenarios())
    with pytest.raises(ConfigError, match=r"file not found; shipped scenarios: .*did you mean 'short-delay'"):
        load_scenario(tmp_path / "short-dealy.toml")
    with pytest.raises(ConfigError, match=r"file not found$"):
        load_scenario(tmp_path / "absent.toml")


def test_the_shipped_schema_is_current_and_valid():
    shipped = json.loads(SCHEMA.read_text(encoding="utf-8"))
    assert shipped == scenario_json_schema(), "regenerate: wavetele scenario schema -o docs/scenario.schema.json"
    jsonschema.Draft202012Validator.check_schema(shipped)


@pytest.mark.parametrize(
    "path",
    [
        *(shipped_path(n) for n in shipped_scenarios()),
        ROOT / "docs" / "traces" / "starlink-ping.toml",
        ROOT / "tests" / "recording" / "sample_scenario.toml",
    ],
    ids=lambda p: p.stem,
)
def test_every_shipped_scenario_validates_against_the_schema(path):
    validator = jsonschema.Draft202012Validator(scenario_json_schema())
    errors = [e.message for e in validator.iter_errors(tomllib.loads(path.read_text(encoding="utf-8")))]
    assert errors == []


def test_the_schema_catches_what_an_editor_should_flag():
    validator = jsonschema.Draft202012Validator(scenario_json_schema())
    errors = sorted(validator.iter_errors(tomllib.loads(THREE)), key=lambda e: list(e.path))
    assert [list(e.path) for e in errors] == [["control", "mode"], ["run"], ["slave", "mass_kg"]]
    assert "duraton_s" in errors[1].message


def test_taplo_config_points_at_the_schema():
    cfg = tomllib.loads((ROOT / ".taplo.toml").read_text(encoding="utf-8"))
    rule = cfg["rule"][0]
    assert (ROOT / rule["schema"]["path"]) == SCHEMA and "common/scenarios/*.toml" in rule["include"]


def test_scenario_check_reports_every_file_and_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(THREE, encoding="utf-8")
    res = subprocess.run(
        [sys.executable, "-m", "wavetele.cli", "scenario", "check", str(bad), str(shipped_path("short-delay"))],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert [f"{bad}:{n}:" in res.stderr for n in (3, 6, 9)] == [True, True, True]
    assert "short-delay: ok" in res.stdout.replace(str(shipped_path("short-delay")), "short-delay")
    out = tmp_path / "schema.json"
    res = subprocess.run(
        [sys.executable, "-m", "wavetele.cli", "scenario", "schema", "-o", str(out)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0 and json.loads(out.read_text(encoding="utf-8")) == scenario_json_schema()
