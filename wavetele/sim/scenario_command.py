"""``wavetele scenario``: list, show, check and document scenarios (its flags: ``scenario_command_args``)."""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

from wavetele.common.config import ConfigError, ConfigErrors
from wavetele.common.config_schema import scenario_json_schema
from wavetele.common.scenario import load_scenario, reference_table, shipped_path, shipped_scenarios

__all__ = ["check_scenarios", "list_scenarios", "reference", "schema", "show_scenario"]


def list_scenarios(args: argparse.Namespace) -> int:
    for name in shipped_scenarios():
        data = tomllib.loads(shipped_path(name).read_text(encoding="utf-8"))
        print(f"{name:24s} {data.get('run', {}).get('description', '')}")
    return 0


def show_scenario(args: argparse.Namespace) -> int:
    print(shipped_path(args.name).read_text(encoding="utf-8"), end="")
    return 0


def check_scenarios(args: argparse.Namespace) -> int:
    """Every error of every file (each with its line), then exit 2 if there was any."""
    failed = 0
    for f in args.files:
        try:
            sc = load_scenario(f)
        except ConfigErrors as exc:
            failed += 1
            for e in exc.errors:
                print(e, file=sys.stderr)
            continue
        except ConfigError as exc:
            failed += 1
            print(exc, file=sys.stderr)
            continue
        print(f"{f}: ok ({sc.run.name}, mode {sc.control.mode}, {sc.run.duration_s:g} s)")
    if failed:
        print(f"wavetele scenario check: {failed} of {len(args.files)} files have errors", file=sys.stderr)
        return 2
    return 0


def schema(args: argparse.Namespace) -> int:
    """The JSON Schema of the scenario format, for editors (taplo / Even Better TOML)."""
    text = json.dumps(scenario_json_schema(), indent=2, ensure_ascii=False) + "\n"
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def reference(args: argparse.Namespace) -> int:
    print(reference_table())
    return 0
