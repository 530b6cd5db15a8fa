"""``wavetele slave``: the robot side — delay identification, eq. 19 compensation, slave robot."""

from __future__ import annotations

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.station_args import add_station_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("slave", help="run the slave (robot side) as a real-time process", description=__doc__)
    add_station_args(p, "slave")
    p.set_defaults(func=LazyCommand("wavetele.slave.process:main"))
