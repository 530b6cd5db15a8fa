"""The new modes are registered, selectable, and shipped with a scenario that states every parameter."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest
from wavetele.common.scenario import MODES, shipped_path
from wavetele.common.scheme_params import SchemeParams
from wavetele.common.schemes import SCHEMES

NEW = {"lcs": "lcs", "energy-monitor": "energy_monitor", "tdpa": "tdpa", "pd-delay": "pd_delay"}


@pytest.mark.parametrize("mode", list(NEW))
def test_mode_is_registered_and_selectable(mode):
    assert mode in MODES and mode in SCHEMES


@pytest.mark.parametrize("mode", list(NEW))
def test_shipped_scenario_states_every_parameter(mode):
    data = tomllib.loads(shipped_path(f"scheme-{mode}").read_text(encoding="utf-8"))
    assert data["control"]["mode"] == mode
    table = NEW[mode]
    cls = {f.name: f.default_factory for f in dataclasses.fields(SchemeParams)}[table]
    assert set(data["control"]["schemes"][table]) == {f.name for f in dataclasses.fields(cls())}
    for section in ("master", "slave", "operator", "identification", "network"):
        assert section in data
