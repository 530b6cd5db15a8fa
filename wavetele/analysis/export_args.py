"""``wavetele export FILE --foxglove -o OUT.mcap``: the recording as JSON channels Foxglove can plot.

Foxglove does not decode msgpack. The export rewrites every message as JSON with a
``jsonschema`` schema (``wavetele.analysis.foxglove``), keeps its log time, publish time and
sequence, names each topic with a leading ``/`` (``/wavetele/<session>/state/slave``, so a
Plot path reads ``/wavetele/<session>/state/slave.x``), and copies metadata and attachments.
Payloads that are not what their key promises (an invalid wave packet) are counted and left out.
Every schema keeps to what Foxglove's JSON Schema parser accepts (docs/recording.md, Foxglove).
"""

from __future__ import annotations

from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser(
        "export", help="convert a recording for other tools (Foxglove: JSON channels with schemas)", description=__doc__
    )
    p.add_argument("file", type=Path, help="an MCAP recording")
    p.add_argument("--foxglove", action="store_true", help="write JSON channels with jsonschema schemas (the only format so far)")
    p.add_argument(
        "-o", "--out", type=Path, metavar="FILE", help="the MCAP file to write (one file; default: <file>-foxglove.mcap)"
    )
    p.add_argument(
        "--layout",
        type=Path,
        metavar="FILE",
        help="also write a Foxglove layout (JSON) for this recording's session: positions, forces, delay, σ/Δ, energy, "
        "packet fates, link, log (import it with Layouts → Import from file)",
    )
    p.add_argument("--keys", action="append", metavar="GLOB", help="only these keys (repeatable; e.g. 'state/*')")
    p.add_argument("--exclude", action="append", default=[], metavar="GLOB", help="leave these keys out (repeatable)")
    add_verbosity_args(p, quiet_help="no progress line")
    p.set_defaults(func=LazyCommand("wavetele.analysis.export:main"))
