"""``wavetele``: one command, with a subcommand per tool. Exit 0 ok, 1 failure, 2 bad usage or input.

Building the parser imports only the commands' light ``*_args`` modules (argparse and the
standard library), so ``--help`` answers without loading numpy, Zenoh or matplotlib; each
command's ``func`` imports its implementation when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from wavetele.kit.log_args import ensure_verbosity_args, verbosity

# subcommand → light module with ``register(subparsers)``; each sets ``func(args) -> int``
COMMANDS = {
    "sim": "wavetele.sim.command_args",
    "paper": "wavetele.study.paper_args",
    "tune-sigma": "wavetele.study.tune_sigma_args",
    "scenario": "wavetele.sim.scenario_command_args",
    "master": "wavetele.master.process_args",
    "slave": "wavetele.slave.process_args",
    "netem": "wavetele.netem.proxy_args",
    "router": "wavetele.stack.router_args",
    "run": "wavetele.stack.run_args",
    "record": "wavetele.recording.recorder_args",
    "recover": "wavetele.recording.recover_args",
    "export": "wavetele.analysis.export_args",
    "info": "wavetele.analysis.info_args",
    "replay": "wavetele.recording.replay_args",
    "view": "wavetele.view.server_args",
    "analyze": "wavetele.analysis.analyze_args",
    "study": "wavetele.study.command_args",
    "soak": "wavetele.bench.soak_args",
    "bench": "wavetele.bench.command_args",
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
    for leaf in _leaves(parser):  # -v/-q on every command, nested ones included
        ensure_verbosity_args(leaf)
    return parser


def _leaves(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    subs = [p for a in parser._actions if isinstance(a, argparse._SubParsersAction) for p in a.choices.values()]
    return [leaf for p in subs for leaf in _leaves(p)] if subs else [parser]


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from wavetele.common.config import ConfigError  # after parsing: --help never needs it
    from wavetele.kit.logs import configure
    from wavetele.kit.shutdown import stop_with_parent

    stop_with_parent()
    logs = configure(args.command, verbosity(args))  # stderr as before, through `logging` (wavetele.kit.logs)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        logs.flush()
        print(f"wavetele {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        logs.flush()
        print(f"wavetele {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        logs.close()


if __name__ == "__main__":
    sys.exit(main())
