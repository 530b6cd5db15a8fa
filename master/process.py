"""``wavetele master``: the operator side — operator model, master device, master wave port (its flags: ``process_args``)."""

from __future__ import annotations

import argparse

from wavetele.kit.station_process import config_from_args, run_station
from wavetele.kit.zenoh_session import zenoh_config

__all__ = ["main"]


def main(args: argparse.Namespace) -> int:
    return run_station(config_from_args(args, "master"), zenoh_config(args))
