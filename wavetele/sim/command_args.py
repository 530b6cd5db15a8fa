"""``wavetele sim``: run a scenario in the deterministic lockstep simulator."""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.common.modes import MODES
from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args

__all__ = ["add_scenario_args", "register"]


def add_scenario_args(p: argparse.ArgumentParser, *, default: str | None = None) -> None:
    if default is None:
        p.add_argument("scenario", help="scenario TOML file, or a shipped scenario name (see 'wavetele scenario list')")
    else:
        p.add_argument("scenario", nargs="?", default=default, help=f"scenario TOML file or shipped name (default: {default})")
    p.add_argument("--mode", choices=MODES, help="override control.mode")
    p.add_argument("--duration", type=float, metavar="S", help="override run.duration_s")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any scenario key (repeatable)")


def register(sub) -> None:
    p = sub.add_parser("sim", help="run a scenario in the deterministic lockstep simulator", description=__doc__)
    add_scenario_args(p)
    p.add_argument(
        "-o", "--out", type=Path, metavar="DIR", help="output folder for its several files (default: out/sim-<name>-<mode>)"
    )
    add_verbosity_args(p, quiet_help="no progress line")
    p.set_defaults(func=LazyCommand("wavetele.sim.command:run_cli"))
