"""``wavetele slave``: the robot side — delay identification, eq. 19 compensation, slave robot."""

from __future__ import annotations

import argparse

from wavetele.kit.station_process import add_station_args, config_from_args, run_station
from wavetele.kit.zenoh_session import zenoh_config

__all__ = ["main", "register"]


def register(sub) -> None:
    p = sub.add_parser("slave", help="run the slave (robot side) as a real-time process", description=__doc__)
    add_station_args(p, "slave")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    return run_station(config_from_args(args, "slave"), zenoh_config(args))
