"""The Zenoh connection flags every wavetele process shares, without importing Zenoh.

Light on purpose: the command line builds its parsers from this module, so ``--help``
never loads the Zenoh library; :mod:`wavetele.kit.zenoh_session` turns the parsed flags
into a Zenoh configuration.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

__all__ = ["EPHEMERAL", "RENDEZVOUS", "add_zenoh_args"]

RENDEZVOUS = "tcp/127.0.0.1:7447"
EPHEMERAL = "tcp/127.0.0.1:0"


def add_zenoh_args(p: argparse.ArgumentParser, *, listens_on_rendezvous: bool = False, short_listen: bool = True) -> None:
    """The connection flags shared by master, slave, netem, record, replay and router.

    Spelled as in Zenoh's own examples (``-e/--connect``, ``-l/--listen``, ``--no-multicast-scouting``,
    ``--cfg``) wherever that collides with nothing of ours; ``-m/--mode`` and ``-c/--config`` do collide
    (the control mode, netem's network file), so those two are ``--zenoh-mode`` and ``--zenoh-config``
    on every command. ``short_listen=False`` leaves ``-l`` to the command (replay's loop, as ``ros2 bag play``).
    """
    g = p.add_argument_group(
        "zenoh",
        textwrap.fill(  # filled here: some commands keep their descriptions as written (RawDescriptionHelpFormatter)
            "Zenoh's example flags where they collide with nothing here; its -m/--mode and -c/--config are "
            "--zenoh-mode and --zenoh-config on every wavetele command (--mode is the control mode, netem's --config "
            "its network file)",
            width=78,
        ),
    )
    g.add_argument("--session", default="default", help="session name: keys live under wavetele/<session>/ (default: default)")
    g.add_argument(
        "--zenoh-mode",
        choices=("peer", "client", "router"),
        default=None,
        help="zenoh mode (default: peer; Zenoh's -m/--mode)",
    )
    default_listen = f"{RENDEZVOUS} and {EPHEMERAL}" if listens_on_rendezvous else EPHEMERAL
    listen = ("-l", "--listen") if short_listen else ("--listen",)
    g.add_argument(
        *listen,
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default: {default_listen})"
        + ("" if short_listen else "; no -l here: -l is --loop"),
    )
    g.add_argument(
        "-e",
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {'none' if listens_on_rendezvous else RENDEZVOUS})",
    )
    g.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="a Zenoh JSON5 configuration file, e.g. for a router or TLS (Zenoh's -c/--config); the flags override it",
    )
    g.add_argument(
        "--multicast-scouting",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="multicast scouting on, or off (--no-multicast-scouting, as in Zenoh's examples); default: off, "
        "or what --zenoh-config says",
    )
    g.add_argument(
        "--cfg", action="append", default=[], metavar="KEY:VALUE", help="set a Zenoh config key to a JSON5 value, repeatable"
    )
    p.set_defaults(_listens_on_rendezvous=listens_on_rendezvous)
