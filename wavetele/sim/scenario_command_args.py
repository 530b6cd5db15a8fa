"""``wavetele scenario``: list, show, check and document scenarios."""

from __future__ import annotations

from wavetele.kit.lazy import LazyCommand

__all__ = ["register"]

IMPL = "wavetele.sim.scenario_command"


def register(sub) -> None:
    p = sub.add_parser("scenario", help="list, show, check or document scenarios", description=__doc__)
    s = p.add_subparsers(dest="action", metavar="ACTION")
    s.required = True
    s.add_parser("list", help="the shipped scenarios").set_defaults(func=LazyCommand(f"{IMPL}:list_scenarios"))
    show = s.add_parser("show", help="print a shipped scenario's TOML")
    show.add_argument("name")
    show.set_defaults(func=LazyCommand(f"{IMPL}:show_scenario"))
    check = s.add_parser("check", help="validate scenario files: every error of each file, with its line (exit 2 if any)")
    check.add_argument("files", nargs="+")
    check.set_defaults(func=LazyCommand(f"{IMPL}:check_scenarios"))
    s.add_parser("reference", help="the Markdown table of every scenario key").set_defaults(func=LazyCommand(f"{IMPL}:reference"))
    schema = s.add_parser(
        "schema",
        help="the JSON Schema of scenario files, for editors (taplo / Even Better TOML: see docs/scenario-reference.md)",
        description="Write the JSON Schema of the scenario format (draft 2020-12). Point taplo at it with a "
        "'#:schema PATH' first line in a scenario or a [[rule]] in .taplo.toml (the repository's own does).",
    )
    schema.add_argument("-o", "--out", metavar="FILE", help="write it to FILE (one file; default: standard output)")
    schema.set_defaults(func=LazyCommand(f"{IMPL}:schema"))
