"""``wavetele router``: a Zenoh router in a Python process, where a topology needs one.

The command's description (its ``--help``) and flags: ``router_args``.
"""

from __future__ import annotations

import argparse
import sys

from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import open_session, zenoh_config

__all__ = ["main"]


def main(args: argparse.Namespace) -> int:
    if args.zenoh_mode is None:
        args.zenoh_mode = "router"
    conf = zenoh_config(args)
    with GracefulStop("router") as stop, open_session(conf) as session:
        token = session.liveliness().declare_token(f"wavetele/{args.session}/alive/router")
        print(f"router: {session.zid()} listening on {conf.get_json('listen/endpoints')}", file=sys.stderr, flush=True)
        stop.event.wait()
        token.undeclare()
    return 0
