"""``wavetele sim``: run a scenario in the deterministic lockstep simulator."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from wavetele.analysis.runfiles import headline_json, write_outputs
from wavetele.common.config import ConfigError, parse_assignment, replace_path
from wavetele.common.scenario import MODES, Scenario, load_scenario
from wavetele.kit.progress import Progress
from wavetele.sim.lockstep import simulate

__all__ = ["add_scenario_args", "apply_overrides", "register", "scenario_from_args"]


def apply_overrides(sc: Scenario, assignments: list[str]) -> Scenario:
    """Apply ``key.path=value`` overrides; the value is parsed as TOML (numbers, strings, tables)."""
    for item in assignments:
        key, value = parse_assignment(item)
        sc = replace_path(sc, key, value, source="--set")
    return sc


def add_scenario_args(p: argparse.ArgumentParser, *, default: str | None = None) -> None:
    if default is None:
        p.add_argument("scenario", help="scenario TOML file, or a shipped scenario name (see 'wavetele scenario list')")
    else:
        p.add_argument("scenario", nargs="?", default=default, help=f"scenario TOML file or shipped name (default: {default})")
    p.add_argument("--mode", choices=MODES, help="override control.mode")
    p.add_argument("--duration", type=float, metavar="S", help="override run.duration_s")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any scenario key (repeatable)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    if args.mode:
        sc = sc.with_mode(args.mode)
    if args.duration is not None:
        if args.duration <= 0:
            raise ConfigError("--duration", "", f"{args.duration} must be positive")
        sc = replace(sc, run=replace(sc.run, duration_s=args.duration))
    return apply_overrides(sc, args.set)


def register(sub) -> None:
    p = sub.add_parser("sim", help="run a scenario in the deterministic lockstep simulator", description=__doc__)
    add_scenario_args(p)
    p.add_argument("--out", type=Path, help="output folder (default: out/sim-<name>-<mode>)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run_cli)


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
