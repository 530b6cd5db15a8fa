"""``wavetele master``: the operator side — operator model, master device, master wave port."""

from __future__ import annotations

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.station_args import add_station_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("master", help="run the master (operator side) as a real-time process", description=__doc__)
    add_station_args(p, "master")
    p.set_defaults(func=LazyCommand("wavetele.master.process:main"))
