"""The flags of a station process (``wavetele master``, ``wavetele slave``), without importing the station.

Light on purpose (argparse and the Zenoh flags only), so ``--help`` loads neither Zenoh
nor numpy; :mod:`wavetele.kit.station_process` turns the parsed flags into a run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.kit.log_args import add_verbosity_args
from wavetele.kit.zenoh_args import add_zenoh_args

__all__ = ["DEFAULT_SCENARIO", "add_station_args"]

DEFAULT_SCENARIO = "paper-fig9"


def add_station_args(p: argparse.ArgumentParser, role: str) -> None:
    p.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"scenario TOML or shipped name (default: {DEFAULT_SCENARIO})"
    )
    p.add_argument("--rate-hz", type=float, help="loop rate (default: the scenario's run.rate_hz, 1000)")
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: the scenario's; 0 = run until stopped)"
    )
    p.add_argument("--mode", help="override control.mode (the control scheme; Zenoh's -m/--mode is --zenoh-mode here)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any scenario key (repeatable)")
    p.add_argument("--direct", action="store_true", help="no netem in between: listen on the peer's sent key")
    p.add_argument("--start-at-ns", type=int, metavar="NS", help="wall-clock time (time.time_ns) of tick 0")
    p.add_argument(
        "--clock-offset-s", type=float, default=0.0, metavar="S", help="shift this process's clock (tests of clock sync)"
    )
    p.add_argument("--telemetry-every", type=int, default=1, metavar="N", help="publish state every N ticks (default 1)")
    p.add_argument("--summary-json", type=Path, metavar="FILE", help="also write the exit summary as JSON")
    add_verbosity_args(p, quiet_help="no closing summary line")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run the control loop SCHED_FIFO at priority N (needs root or CAP_SYS_NICE; default 0: normal scheduling)",
    )
    add_zenoh_args(p, listens_on_rendezvous=(role == "slave"))
