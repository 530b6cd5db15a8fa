"""``wavetele study``: run a grid of scenarios in the lockstep simulator, then write a report of tables and figures.

The command's description (its ``--help``) and flags: ``command_args``.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

from wavetele import __version__
from wavetele.common.config import ConfigError, parse_assignment
from wavetele.common.scenario import MODES
from wavetele.kit import strict_json
from wavetele.study.plan import Plan, known_estimators, plan, unknown_names
from wavetele.study.progress import RunProgress
from wavetele.study.report import headline, section
from wavetele.study.results import StudyResult
from wavetele.study.runs import Outcome, resolve_scheduler, run_all, stored_record
from wavetele.study.spec import Study, load_studies

__all__ = ["StudyConfig", "StudySummary", "run_study"]

SIM_SPEED_X = 20.0  # lockstep simulation speed per core (measured: 19–24× real time at 1 kHz)


@dataclass(frozen=True)
class StudyConfig:
    specs: tuple[str, ...]  # spec files or shipped spec names
    out: Path  # study folder: runs/, report.md, PNGs
    quick: bool = False  # each spec's [quick] variant
    overrides: tuple[str, ...] = ()  # KEY=VALUE applied to every run (over the spec's)
    workers: int = os.cpu_count() or 1  # worker processes of the local cluster (1: in this process)
    force: bool = False  # simulate even the runs already stored
    dry_run: bool = False  # plan and count only
    scheduler: str | None = None  # an existing Dask cluster (tcp://HOST:8786); None: DASK_SCHEDULER_ADDRESS or local


@dataclass
class StudySummary:
    plans: list[Plan]
    outcome: Outcome | None  # None for a dry run
    report: Path | None
    elapsed_s: float


def _studies(cfg: StudyConfig) -> list[Study]:
    extra = dict(parse_assignment(item) for item in cfg.overrides)
    studies = [s for spec in cfg.specs for s in load_studies(spec, quick=cfg.quick, extra=extra)]
    names = [s.name for s in studies]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ConfigError("wavetele study", "", f"two studies are named {dup!r} (their figures would overwrite each other)")
    return studies


def command_line(cfg: StudyConfig) -> str:
    """The command that regenerates this report (stored runs are reused)."""
    parts = ["wavetele study", *cfg.specs, "--out", str(cfg.out)]
    if cfg.quick:
        parts.append("--quick")
    parts += [f"--set '{item}'" for item in cfg.overrides]
    return " ".join(parts)


def build_line() -> str:
    """Which modes and estimators this build has (the specs' optional values plug in when they land)."""
    modes = [m for m in MODES if not unknown_names({"control.mode": m})]
    return f"modes {', '.join(modes)}; estimators {', '.join(known_estimators())}"


def run_study(cfg: StudyConfig, *, progress: RunProgress | None = None) -> StudySummary:
    """Plan every spec (failing before any simulation on a bad one), run what is missing, write the report."""
    t0 = time.monotonic()
    plans = [plan(s) for s in _studies(cfg)]
    if cfg.dry_run:
        return StudySummary(plans, None, None, time.monotonic() - t0)
    runs = [r for p in plans for r in p.runs]
    outcome = run_all(runs, cfg.out, workers=cfg.workers, force=cfg.force, scheduler=cfg.scheduler, progress=progress)
    if progress is not None:
        progress.done()
    results = [StudyResult.collect(p, cfg.out, outcome.records, outcome.failures) for p in plans]
    elapsed = time.monotonic() - t0
    report = _write_report(cfg, results, outcome, elapsed)
    return StudySummary(plans, outcome, report, elapsed)


def _write_report(cfg: StudyConfig, results: list[StudyResult], outcome: Outcome, elapsed_s: float) -> Path:
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    top = headline(results, out)
    n_runs = len({r.key for res in results for r in res.plan.runs})
    lines = [
        "# wavetele study" + (f": {results[0].plan.study.title}" if len(results) == 1 else ""),
        "",
        f"Produced by `{command_line(cfg)}` (wavetele {__version__}, {time.strftime('%Y-%m-%d %H:%M')}); the same command",
        "regenerates it, reusing the runs stored under `runs/` and simulating only missing ones (`--force` redoes all).",
        "",
        f"{n_runs} distinct runs: {outcome.simulated} simulated now on {outcome.where}, {outcome.reused} reused, "
        f"{len(outcome.failures)} failed; {elapsed_s / 60:.1f} min. This build: {build_line()}.",
        "",
        "Metrics are defined in `common/metrics.py` (tracking RMSE, stable, channel energy, delay identification) and",
        "`wavetele/study_metrics.py` (error statistics, plateau drift, contact force error, passivity observers, σ).",
        "",
    ]
    if len(results) > 1:
        lines += [f"- [{res.plan.study.title}](#{_anchor(res.plan.study.title)})" for res in results] + [""]
    if top:
        lines += ["## Headline", "", *top]
    for res in results:
        lines += section(res, out)
    report = out / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    (out / "headline.md").write_text("\n".join(top).rstrip() + "\n", encoding="utf-8")
    rows = [
        {
            "study": res.plan.study.name,
            "coords": r.coords,
            "key": r.key,
            "scenario": r.scenario,
            "overrides": r.overrides,
            "metrics": m,
        }
        for res in results
        for r, m in res.done
    ]
    (out / "results.json").write_text(strict_json.dumps(rows, indent=1), encoding="utf-8")
    return report


def _anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, spaces to dashes, punctuation dropped."""
    return "".join(ch for ch in title.lower().replace(" ", "-") if ch.isalnum() or ch in "-_")


def main(args: argparse.Namespace) -> int:
    cfg = StudyConfig(
        specs=tuple(args.specs),
        out=args.out,
        quick=args.quick,
        overrides=tuple(args.set),
        workers=max(1, args.workers),
        force=args.force,
        dry_run=args.dry_run,
        scheduler=args.scheduler,
    )
    summary = run_study(cfg, progress=RunProgress("study", enabled=not args.quiet and not args.dry_run))
    if cfg.dry_run:
        _print_plan(cfg, summary.plans)
        return 0
    o = summary.outcome
    assert o is not None and summary.report is not None
    print(f"{o.simulated} runs simulated, {o.reused} reused, {len(o.failures)} failed in {summary.elapsed_s / 60:.1f} min")
    print(f"wrote {summary.report} (headline: {cfg.out / 'headline.md'}, all metrics: {cfg.out / 'results.json'})")
    return 1 if o.failures else 0


def _print_plan(cfg: StudyConfig, plans: list[Plan]) -> None:
    seen: set[str] = set()
    for p in plans:
        new = [r for r in p.runs if r.key not in seen]
        seen.update(r.key for r in new)
        todo = [r for r in new if cfg.force or stored_record(cfg.out, r) is None]
        local = resolve_scheduler(cfg.scheduler) is None
        where = f"on {cfg.workers}" if local else "on one core; divide by the cluster's worker count"
        est = sum(r.duration_s for r in todo) / SIM_SPEED_X / (cfg.workers if local else 1)
        left = "".join(f"; left out {axis}={label}" for axis, label, _ in p.left_out)
        print(f"{p.study.name:16s} {len(p.runs):4d} runs, {len(todo):4d} to simulate (≈ {est / 60:.1f} min {where}){left}")
