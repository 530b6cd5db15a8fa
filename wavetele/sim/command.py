"""``wavetele sim``: run a scenario in the deterministic lockstep simulator (its flags: ``command_args``)."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from wavetele.analysis.runfiles import headline_json, write_outputs
from wavetele.common.config import ConfigError, parse_assignment, replace_path
from wavetele.common.scenario import Scenario, load_scenario
from wavetele.kit.progress import Progress
from wavetele.sim.lockstep import simulate

__all__ = ["apply_overrides", "run_cli", "scenario_from_args"]


def apply_overrides(sc: Scenario, assignments: list[str]) -> Scenario:
    """Apply ``key.path=value`` overrides; the value is parsed as TOML (numbers, strings, tables)."""
    for item in assignments:
        key, value = parse_assignment(item)
        sc = replace_path(sc, key, value, source="--set")
    return sc


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    if args.mode:
        sc = sc.with_mode(args.mode)
    if args.duration is not None:
        if args.duration <= 0:
            raise ConfigError("--duration", "", f"{args.duration} must be positive")
        sc = replace(sc, run=replace(sc.run, duration_s=args.duration))
    return apply_overrides(sc, args.set)


def run_cli(args: argparse.Namespace) -> int:
    sc = scenario_from_args(args)
    out = args.out or Path("out") / f"sim-{sc.run.name}-{sc.control.mode}"
    progress = Progress(f"sim {sc.run.name}", enabled=not args.quiet)
    t0 = time.perf_counter()
    result = simulate(sc, progress=progress)
    elapsed = time.perf_counter() - t0
    progress.done()
    metrics = write_outputs(
        out, sc, result.series, {"wall_s": elapsed, "speed_x_realtime": sc.run.duration_s / elapsed, "packets": result.packets}
    )
    print(headline_json(metrics))
    print(f"wrote {out}/metrics.json, series.npz, overview.png ({sc.run.duration_s / elapsed:.0f}× real time)")
    return 0
