"""``wavetele router``: a Zenoh router in a Python process, where a topology needs one.

The command's description (its ``--help``) and flags: ``router_args``.
"""

from __future__ import annotations

import argparse
import logging

from wavetele.common.keys import SessionKeys
from wavetele.kit.logs import publish_logs
from wavetele.kit.shutdown import GracefulStop
from wavetele.kit.zenoh_session import open_session, zenoh_config

__all__ = ["main"]

log = logging.getLogger(__name__)


def main(args: argparse.Namespace) -> int:
    if args.zenoh_mode is None:
        args.zenoh_mode = "router"
    conf = zenoh_config(args)
    keys = SessionKeys(args.session)
    with GracefulStop("router") as stop, open_session(conf) as session, publish_logs(session, keys.log("router"), "router"):
        token = session.liveliness().declare_token(keys.alive("router"))
        log.info("%s listening on %s", session.zid(), conf.get_json("listen/endpoints"))
        stop.event.wait()
        token.undeclare()
    return 0
