"""``wavetele router``: a Zenoh router in a Python process, where a topology needs one.

No ``zenohd`` binary is installable here, but the Python library opens a session in
router mode, which relays between peers and clients that cannot reach each other
directly (e.g. across machines, or clients behind one host).
"""

from __future__ import annotations

import argparse
import sys

from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import add_zenoh_args, open_session, zenoh_config

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("router", help="run a Zenoh router (relays between peers and clients)", description=__doc__)
    add_zenoh_args(p, listens_on_rendezvous=True)
    p.set_defaults(func=main)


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
