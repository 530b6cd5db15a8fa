"""``wavetele scenario``: list, show, check and document scenarios (its flags: ``scenario_command_args``)."""

from __future__ import annotations

import argparse
import tomllib

from wavetele.common.scenario import load_scenario, reference_table, shipped_path, shipped_scenarios

__all__ = ["check_scenarios", "list_scenarios", "reference", "show_scenario"]


def list_scenarios(args: argparse.Namespace) -> int:
    for name in shipped_scenarios():
        data = tomllib.loads(shipped_path(name).read_text(encoding="utf-8"))
        print(f"{name:24s} {data.get('run', {}).get('description', '')}")
    return 0


def show_scenario(args: argparse.Namespace) -> int:
    print(shipped_path(args.name).read_text(encoding="utf-8"), end="")
    return 0


def check_scenarios(args: argparse.Namespace) -> int:
    for f in args.files:
        sc = load_scenario(f)
        print(f"{f}: ok ({sc.run.name}, mode {sc.control.mode}, {sc.run.duration_s:g} s)")
    return 0


def reference(args: argparse.Namespace) -> int:
    print(reference_table())
    return 0
