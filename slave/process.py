"""``wavetele slave``: the robot side — delay identification, eq. 19 compensation, slave robot (its flags: ``process_args``).

The process is the shared station loop (``wavetele.kit.station_process``) run with this role:
the slave sends on ``s2m``, receives on ``m2s``, and steps ``SlaveStation``.
"""

from __future__ import annotations

import argparse

from wavetele.common.keys import BACKWARD, FORWARD
from wavetele.slave.station import SlaveStation

from wavetele.kit.station_process import Role, config_from_args, run_station
from wavetele.kit.zenoh_session import zenoh_config

__all__ = ["SLAVE", "main"]

SLAVE = Role("slave", peer="master", out_dir=BACKWARD.key, in_dir=FORWARD.key, direction_in=FORWARD.code, station=SlaveStation)


def main(args: argparse.Namespace) -> int:
    return run_station(config_from_args(args, SLAVE), zenoh_config(args))
