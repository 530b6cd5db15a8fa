"""``wavetele``: one command, with a subcommand per tool. Exit 0 ok, 1 failure, 2 bad usage or input."""

from __future__ import annotations

import argparse
import importlib
import sys

from wavetele.common.config import ConfigError

# subcommand → module with ``register(subparsers)``; each sets ``func(args) -> int``
COMMANDS = {
    "sim": "wavetele.sim.command",
    "paper": "wavetele.study.paper",
    "tune-sigma": "wavetele.study.tune_sigma",
    "scenario": "wavetele.sim.scenario_command",
    "master": "wavetele.master.process",
    "slave": "wavetele.slave.process",
    "netem": "wavetele.netem.proxy",
    "router": "wavetele.stack.router",
    "run": "wavetele.stack.run",
    "record": "wavetele.recording.recorder",
    "recover": "wavetele.recording.recover",
    "export": "wavetele.analysis.export",
    "info": "wavetele.analysis.info",
    "replay": "wavetele.recording.replay",
    "analyze": "wavetele.analysis.analyze",
    "study": "wavetele.study.command",
    "soak": "wavetele.bench.soak",
    "bench": "wavetele.bench.command",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wavetele", description="Bilateral (force-reflecting) teleoperation over networks with time-varying delay."
    )
    from wavetele import __version__

    parser.add_argument("--version", action="version", version=f"wavetele {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMANDS.values():
        importlib.import_module(module).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"wavetele {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"wavetele {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
