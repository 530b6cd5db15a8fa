"""A run is a pure function of its effective scenario, the files it names and the code; its key says so.

Editing a trace or a base scenario reruns the runs that use it and nothing else; touching a
file without changing it reruns nothing; other code reruns everything; a task carries its
files, so it runs with the originals gone; a worker with other code refuses; the code hash
covers every module a run imports.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import textwrap

import pytest

from wavetele.study import codehash, plan, runs, task
from wavetele.study.command import StudyConfig, run_study
from wavetele.study.plan import build_scenario
from wavetele.study.progress import RunProgress
from wavetele.study.runs import make_task
from wavetele.study.spec import load_studies
from wavetele.study.task import run_task

pytestmark = pytest.mark.timeout(120)

SPEC = """
[study]
name = "files"
title = "Runs that name files"

[set]
"run.duration_s" = 1.0
"run.rate_hz" = 200.0

[grid]
mode = { key = "control.mode", values = ["wave", "wave-integral"] }

[grid.delay]
cases = [
  { label = "trace", scenario = "base-trace.toml" },
  { label = "const", scenario = "base-const.toml" },
]

[[output]]
kind = "matrix"
rows = "mode"
columns = "delay"
metric = "tracking_rmse"
"""
TRACE_BASE = """
[network.forward.delay]
kind = "trace"
path = "delays.txt"
interval_s = 0.25
[network.backward.delay]
kind = "constant"
value_s = 0.05
"""
CONST_BASE = """
[master]
mass_kg = 1.0
[network.forward.delay]
kind = "constant"
value_s = 0.1
"""


@pytest.fixture
def study(write_spec, tmp_path):
    (tmp_path / "delays.txt").write_text("0.05\n0.10\n0.15\n0.10\n", encoding="utf-8")
    write_spec(TRACE_BASE, "base-trace.toml")
    write_spec(CONST_BASE, "base-const.toml")
    return StudyConfig(specs=(str(write_spec(SPEC)),), out=tmp_path / "out", workers=1)


def _counts(cfg: StudyConfig, **kw) -> tuple[int, int]:
    o = run_study(StudyConfig(**{**cfg.__dict__, **kw})).outcome
    assert o is not None and not o.failures, o.failures if o else None
    return o.simulated, o.reused


def test_an_edited_file_reruns_only_the_runs_that_name_it(study, tmp_path, monkeypatch):
    assert _counts(study) == (4, 0)
    assert _counts(study) == (0, 4)
    trace = tmp_path / "delays.txt"
    trace.write_text(trace.read_text(encoding="utf-8"), encoding="utf-8")  # touched, not changed
    assert _counts(study) == (0, 4)
    trace.write_text("0.05\n0.20\n0.15\n0.10\n", encoding="utf-8")
    assert _counts(study) == (2, 2)
    base = tmp_path / "base-const.toml"
    base.write_text(base.read_text(encoding="utf-8").replace("mass_kg = 1.0", "mass_kg = 1.5"), encoding="utf-8")
    assert _counts(study) == (2, 2)
    assert _counts(study, force=True) == (4, 0)
    for module in (plan, runs, task):  # the installed code changed (planner, client and worker alike)
        monkeypatch.setattr(module, "code_hash", lambda: "another code")
    assert _counts(study) == (4, 0)


def test_a_task_carries_its_files_and_runs_with_the_originals_gone(study, tmp_path):
    (the_plan,) = [plan.plan(s) for s in load_studies(study.specs[0])]
    traced = next(r for r in the_plan.runs if r.coords["delay"] == "trace")
    assert len(traced.files) == 1 and str(tmp_path) not in traced.text and "file:" in traced.text
    t = make_task(traced)
    before = run_task(t)
    (tmp_path / "delays.txt").unlink()
    after = run_task(t)
    assert "error" not in after, after.get("error")
    timing = ("wall_s", "cpu_s")
    assert {k: v for k, v in after["metrics"].items() if k not in timing} == {
        k: v for k, v in before["metrics"].items() if k not in timing
    }


def test_a_worker_with_other_code_refuses_the_task(study):
    (the_plan,) = [plan.plan(s) for s in load_studies(study.specs[0])]
    res = run_task(make_task(the_plan.runs[0], code="0000000000000000"))
    assert res["refused"] and "CodeMismatch" in res["error"] and codehash.code_hash() in res["error"]
    assert "metrics" not in res


def test_a_failed_run_reports_its_scenario_and_traceback(study, monkeypatch, capsys):
    def breaks(sc):
        raise RuntimeError("broken on purpose")

    monkeypatch.setattr(task, "simulate", breaks)
    stream = io.StringIO()
    o = run_study(study, progress=RunProgress(stream=stream)).outcome
    assert o is not None and len(o.failures) == 4 and o.failures[next(iter(o.failures))] == "RuntimeError: broken on purpose"
    log = stream.getvalue()
    assert "FAILED run " in log and "Traceback (most recent call last)" in log and "base-trace.toml" in log
    assert "4/4 runs, 4 failed" in log
    error = (study.out / "runs" / next(iter(o.failures)) / "error.txt").read_text(encoding="utf-8")
    assert "Traceback" in error and "effective scenario:" in error


def test_the_progress_line_counts_rate_and_eta():
    now = [0.0]
    stream = io.StringIO()
    p = RunProgress(stream=stream, clock=lambda: now[0])
    p.start(10, 3)
    now[0] = 4.0
    p.update(2, 0)
    assert p.line() == "study [######                        ] 2/10 runs, 0.50 runs/s, ETA 0:16 (3 stored)"
    now[0] = 20.0
    p.update(9, 1)
    assert p.line().endswith("10/10 runs, 1 failed, 0.50 runs/s, 0:20 elapsed (3 stored)")
    assert stream.getvalue().count("\n") == 3  # not a terminal: start, the 20 % line, the last


def test_the_text_a_worker_runs_is_the_scenario_the_plan_built():
    for s in load_studies("all", quick=True):
        for r in plan.plan(s).runs:
            assert task.scenario_from_dict(json.loads(r.text)) == build_scenario(r.scenario, r.overrides), r.key


def test_the_code_hash_covers_every_module_a_run_imports(study):
    (the_plan,) = [plan.plan(s) for s in load_studies(study.specs[0])]
    t = make_task(the_plan.runs[0])
    script = textwrap.dedent(
        """
        import pickle, sys
        from wavetele.study.task import run_task
        res = run_task(pickle.loads(sys.stdin.buffer.read()))
        assert "metrics" in res, res
        print("\\n".join(sorted(m.__file__ for n, m in list(sys.modules.items()) if n.startswith("wavetele") and m.__file__)))
        """
    )
    import pickle

    out = subprocess.run([sys.executable, "-c", script], input=pickle.dumps(t), capture_output=True, check=True, timeout=60)
    imported = set(out.stdout.decode().split())
    covered = {str(p) for p in codehash.source_files().values()}
    assert imported and imported <= covered, sorted(imported - covered)
