"""``wavetele master``: the operator side — operator model, master device, master wave port (its flags: ``process_args``).

The process is the shared station loop (``wavetele.kit.station_process``) run with this role:
the master sends on ``m2s``, receives on ``s2m``, and steps ``MasterStation``.
"""

from __future__ import annotations

import argparse

from wavetele.common.keys import BACKWARD, FORWARD
from wavetele.master.station import MasterStation

from wavetele.kit.station_process import Role, config_from_args, run_station
from wavetele.kit.zenoh_session import zenoh_config

__all__ = ["MASTER", "main"]

MASTER = Role("master", peer="slave", out_dir=FORWARD.key, in_dir=BACKWARD.key, direction_in=BACKWARD.code, station=MasterStation)


def main(args: argparse.Namespace) -> int:
    return run_station(config_from_args(args, MASTER), zenoh_config(args))
