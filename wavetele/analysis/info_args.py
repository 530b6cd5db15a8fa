"""``wavetele info FILE``: what a recording holds, like ``mcap info``.

Channels with message counts, rates and time spans; per wave key the sequence-number gaps
(packets never seen), duplicates and reorderings, counted per sender incarnation; metadata
and attachments. ``--json`` prints the same as one JSON object.
"""

from __future__ import annotations

from pathlib import Path

from wavetele.kit.lazy import LazyCommand

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("info", help="channels, counts, rates, time span and sequence gaps of a recording", description=__doc__)
    p.add_argument("file", type=Path, help="an MCAP recording")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=LazyCommand("wavetele.analysis.info:main"))
