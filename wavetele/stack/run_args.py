"""``wavetele run``: the main job — recorder, netem, slave and master as separate OS processes.

On localhost: a rendezvous endpoint on a free port (this process's own Zenoh session in
router mode, which the children connect to; they gossip and link directly), children
started in their own process groups, readiness by polling their liveliness tokens, a
common start time so the delay profiles line up with the simulator, a live status line,
and at the end: every child reaped, ``run.mcap``, ``metrics.json`` and the plots.
"""

from __future__ import annotations

from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args
from wavetele.kit.station_args import DEFAULT_SCENARIO
from wavetele.netem.impairment_args import add_impairment_args
from wavetele.view.server_args import DEFAULT_PORT as VIEW_PORT

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="the main job: netem, slave, master and recorder as real processes on localhost", description=__doc__
    )
    p.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"scenario TOML or shipped name (default: {DEFAULT_SCENARIO})"
    )
    p.add_argument("--duration", type=float, metavar="S", help="override run.duration_s")
    p.add_argument("--mode", help="override control.mode (the control scheme)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any scenario key (repeatable)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        metavar="DIR",
        help="output folder for its several files: run.mcap, metrics.json, plots, logs (default: recordings/run-<name>-<time>)",
    )
    p.add_argument("--session", help="session name (default: a fresh random one)")
    p.add_argument("--no-netem", action="store_true", help="connect master and slave directly")
    add_verbosity_args(p, quiet_help="no status line")
    p.add_argument(
        "--view",
        nargs="?",
        type=int,
        const=VIEW_PORT,
        default=None,
        metavar="PORT",
        help=f"also serve a live Foxglove view on ws://127.0.0.1:PORT (default port {VIEW_PORT}; 0: any free one), "
        "a process of its own whose CPU is counted with the others (wavetele view --help)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=10,
        metavar="N",
        help="SCHED_FIFO priority for the loops and netem's release thread, where permitted (0: off; default 10)",
    )
    add_impairment_args(p, base="the scenario's [network] (what netem and the comparison with the simulator use)")
    p.set_defaults(func=LazyCommand("wavetele.stack.run:main"))
