"""From a study to its runs: the grid's product, each run's scenario checked before anything is simulated.

A run is named by a hash of its *effective scenario* (the base with every override applied,
as canonical text, with the contents of every file it names: traces, histograms, σ tables)
and of the code that runs it (:mod:`wavetele.study.codehash`); so ``60`` and ``60.0``, or a
table written with and without its defaults, are the same run, and an edited base scenario,
trace or control law is a new one. Two specs, or two invocations, that ask for the same run
share its stored result. The report still shows each run's *effective overrides*: for every
key the spec sets, the value the built scenario holds there.

Modes and estimators are taken by name from the spec and checked against this build
(``common.scenario.MODES``, the scheme registry, ``make_estimator``): another engineer's new
mode plugs in when it lands. Unknown required names fail with one message naming all of
them; optional ones are left out and listed.
"""

from __future__ import annotations

import copy
import functools
import itertools
import os
import typing
from dataclasses import dataclass, field, replace
from typing import Any

from wavetele.common.config import ConfigError, set_dotted, to_dict
from wavetele.common.identification import IdentificationConfig, make_estimator
from wavetele.common.scenario import MODES, Scenario, load_scenario, scenario_from_dict, scenario_path
from wavetele.study.codehash import code_hash
from wavetele.study.spec import Output, Study
from wavetele.study.task import run_key, scenario_text

__all__ = ["Plan", "Run", "build_scenario", "known_estimators", "plan", "selected", "unknown_names"]

MAX_LISTED_PROBLEMS = 12


@dataclass(frozen=True)
class Run:
    study: str
    coords: dict[str, str]  # axis name → case label
    scenario: str  # base scenario (shipped name or absolute path)
    overrides: dict[str, Any]  # effective: dotted key → value as the scenario holds it
    key: str  # hash of the effective scenario (with its files' contents) and the code: names the stored result
    duration_s: float  # simulated time (for estimates)
    keep_series: bool = False  # a traces output shows this run
    text: str = ""  # the effective scenario, canonical JSON (files as file:<sha256>/<name>): what a worker runs
    files: tuple[tuple[str, str], ...] = ()  # (sha256, path here) of every file the scenario names


@dataclass
class Plan:
    study: Study
    runs: list[Run] = field(default_factory=list)
    left_out: list[tuple[str, str, str]] = field(default_factory=list)  # (axis, label, why) of optional cases


def selected(coords: dict[str, str], where: dict[str, tuple[str, ...]]) -> bool:
    """Whether a run's coordinates pass an output's ``where`` filter."""
    return all(coords[axis] in labels for axis, labels in where.items())


@functools.cache
def _base_cached(name: str, mtime_ns: int, size: int) -> dict:
    return to_dict(load_scenario(name))


def _base(name: str) -> dict:
    """The base scenario as a dict, read again when its file changes (an edited base is a new run)."""
    try:
        st = os.stat(scenario_path(name))
    except OSError:
        return _base_cached(name, 0, 0)  # load_scenario says what is wrong
    return _base_cached(name, st.st_mtime_ns, st.st_size)


def build_scenario(scenario: str, overrides: dict[str, Any], *, source: str = "study") -> Scenario:
    """The base scenario with the overrides applied in sorted key order, validated once."""
    data = copy.deepcopy(_base(scenario))
    for key in sorted(overrides):
        set_dotted(data, key, copy.deepcopy(overrides[key]), source=source)
    return scenario_from_dict(data, source=source)


@functools.cache
def _estimator_known(name: str) -> bool:
    if name == "none":
        return True
    cfg = replace(IdentificationConfig(), estimator=name)  # type: ignore[arg-type]
    return make_estimator(cfg, 1e-3) is not None


def known_estimators() -> list[str]:
    """The estimator names the scenario format lists and ``make_estimator`` builds."""
    names = typing.get_args(typing.get_type_hints(IdentificationConfig)["estimator"])
    return [n for n in names if _estimator_known(n)]


def _schemes() -> dict:
    from wavetele.common.schemes import SCHEMES  # imports every registered scheme module

    return SCHEMES


def unknown_names(overrides: dict[str, Any]) -> list[str]:
    """Problems with the mode and estimator a run names (empty when this build knows both)."""
    problems = []
    mode = overrides.get("control.mode")
    if mode is not None and mode not in MODES:
        problems.append(f"control.mode {mode!r} is not a mode of this build (common.scenario.MODES: {', '.join(MODES)})")
    elif mode is not None and mode not in _schemes():
        problems.append(f"control.mode {mode!r} has no scheme registered in common.schemes yet")
    est = overrides.get("identification.estimator")
    if est is not None and not _estimator_known(str(est)):
        problems.append(
            f"identification.estimator {est!r} is not known to this build (make_estimator builds: {', '.join(known_estimators())})"
        )
    return problems


def _effective(sc: Scenario, overrides: dict[str, Any]) -> dict[str, Any]:
    data = sc.to_dict()
    effective = {}
    for key in sorted(overrides):
        node: Any = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        effective[key] = overrides[key] if node is None else node
    return effective


def _shows_series(outputs: tuple[Output, ...], coords: dict[str, str]) -> bool:
    return any(o.kind == "traces" and selected(coords, o.where) for o in outputs)


def plan(study: Study) -> Plan:
    """Every run of the study, checked; raises :class:`ConfigError` naming every required problem."""
    out = Plan(study)
    problems: dict[str, str] = {}  # problem → the first run it was found in
    left_out: dict[tuple[str, str], str] = {}
    for cases in itertools.product(*(a.cases for a in study.axes)):
        coords = {a.name: c.label for a, c in zip(study.axes, cases, strict=True)}
        where = ", ".join(f"{k}={v}" for k, v in coords.items())
        scenario = next((c.scenario for c in reversed(cases) if c.scenario), study.scenario)
        overrides = dict(study.fixed)
        for c in cases:
            overrides.update(c.overrides)
        overrides.update(study.forced)
        found = unknown_names(overrides)
        sc = None
        text, files = "", {}
        if not found:
            try:
                sc = build_scenario(scenario, overrides, source=f"{scenario} + overrides")
                text, files = scenario_text(sc)
            except ConfigError as exc:
                found, sc = [str(exc)], None
            except OSError as exc:
                found, sc = [f"cannot read a file the scenario names: {exc}"], None
        if sc is None:
            optional = [(a.name, c) for a, c in zip(study.axes, cases, strict=True) if c.optional]
            if optional:
                for axis, c in optional:
                    left_out.setdefault((axis, c.label), found[0])
            else:
                for p in found:
                    problems.setdefault(p, where)
            continue
        out.runs.append(
            Run(
                study.name,
                coords,
                scenario,
                _effective(sc, overrides),
                run_key(code_hash(), text),
                sc.run.duration_s,
                _shows_series(study.outputs, coords),
                text,
                tuple(sorted(files.items())),
            )
        )
    if problems:
        listed = [f"{p} (first in run {w})" for p, w in list(problems.items())[:MAX_LISTED_PROBLEMS]]
        more = len(problems) - len(listed)
        raise ConfigError(
            str(study.source), "grid", "\n  " + "\n  ".join(listed) + (f"\n  … and {more} more" if more > 0 else "")
        )
    out.left_out = [(axis, label, why) for (axis, label), why in left_out.items()]
    return out
