"""The Zenoh connection flags every wavetele process shares, without importing Zenoh.

Light on purpose: the command line builds its parsers from this module, so ``--help``
never loads the Zenoh library; :mod:`wavetele.kit.zenoh_session` turns the parsed flags
into a Zenoh configuration.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["EPHEMERAL", "RENDEZVOUS", "add_zenoh_args"]

RENDEZVOUS = "tcp/127.0.0.1:7447"
EPHEMERAL = "tcp/127.0.0.1:0"


def add_zenoh_args(p: argparse.ArgumentParser, *, listens_on_rendezvous: bool = False) -> None:
    """The connection flags shared by master, slave, netem, record, replay and router."""
    g = p.add_argument_group("zenoh")
    g.add_argument("--session", default="default", help="session name: keys live under wavetele/<session>/ (default: default)")
    g.add_argument("--zenoh-mode", choices=("peer", "client", "router"), default=None, help="zenoh mode (default: peer)")
    default_listen = f"{RENDEZVOUS} and {EPHEMERAL}" if listens_on_rendezvous else EPHEMERAL
    g.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help=f"endpoint to listen on, repeatable (default: {default_listen})"
    )
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {'none' if listens_on_rendezvous else RENDEZVOUS})",
    )
    g.add_argument(
        "--zenoh-config", type=Path, metavar="FILE", help="a Zenoh JSON5 configuration file (e.g. for a router or TLS)"
    )
    g.add_argument("--multicast-scouting", action="store_true", help="enable multicast scouting (off by default)")
    g.add_argument(
        "--cfg", action="append", default=[], metavar="KEY:VALUE", help="set a Zenoh config key to a JSON5 value, repeatable"
    )
    p.set_defaults(_listens_on_rendezvous=listens_on_rendezvous)
