"""``wavetele scenario``: list, show, check and document scenarios."""

from __future__ import annotations

import argparse
import tomllib

from wavetele.common.scenario import load_scenario, reference_table, shipped_path, shipped_scenarios

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("scenario", help="list, show, check or document scenarios", description=__doc__)
    s = p.add_subparsers(dest="action", metavar="ACTION")
    s.required = True
    s.add_parser("list", help="the shipped scenarios").set_defaults(func=_list)
    show = s.add_parser("show", help="print a shipped scenario's TOML")
    show.add_argument("name")
    show.set_defaults(func=_show)
    check = s.add_parser("check", help="validate scenario files (exit 2 on the first error)")
    check.add_argument("files", nargs="+")
    check.set_defaults(func=_check)
    s.add_parser("reference", help="the Markdown table of every scenario key").set_defaults(func=_reference)


def _list(args: argparse.Namespace) -> int:
    for name in shipped_scenarios():
        data = tomllib.loads(shipped_path(name).read_text(encoding="utf-8"))
        print(f"{name:24s} {data.get('run', {}).get('description', '')}")
    return 0


def _show(args: argparse.Namespace) -> int:
    print(shipped_path(args.name).read_text(encoding="utf-8"), end="")
    return 0


def _check(args: argparse.Namespace) -> int:
    for f in args.files:
        sc = load_scenario(f)
        print(f"{f}: ok ({sc.run.name}, mode {sc.control.mode}, {sc.run.duration_s:g} s)")
    return 0


def _reference(args: argparse.Namespace) -> int:
    print(reference_table())
    return 0
