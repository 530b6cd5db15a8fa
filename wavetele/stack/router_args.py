"""``wavetele router``: a Zenoh router in a Python process, where a topology needs one.

It needs no ``zenohd`` binary: the Python library opens a session in router mode, which
relays between peers and clients that cannot reach each other directly (e.g. across
machines, or clients behind one host).
"""

from __future__ import annotations

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.zenoh_args import add_zenoh_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("router", help="run a Zenoh router (relays between peers and clients)", description=__doc__)
    add_zenoh_args(p, listens_on_rendezvous=True)
    p.set_defaults(func=LazyCommand("wavetele.stack.router:main"))
