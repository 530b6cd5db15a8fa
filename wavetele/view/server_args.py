"""``wavetele view``: watch a running session live in Foxglove, from a process of its own.

A Foxglove WebSocket server (``foxglove-sdk``) on 127.0.0.1:8765 by default, fed from the
session's batched telemetry, decimated to --rate-hz (50 by default: one row per station batch):
master and slave state (positions, forces, identified delay, σ and Δ, channel energy), netem's
truth rows (the true delay, packet fates) and counters, meta, liveliness, the processes' log
records (log/<role>, with their levels), and — with --logs — the lines of log files (for what a
process prints outside logging). It subscribes to what the recorder does, never to a wave key, and holds its
telemetry in bounded rings that drop the oldest when it falls behind: it never slows a station.

Open it in Foxglove: Open connection → Foxglove WebSocket → ws://127.0.0.1:8765; then
Layouts → Import from file: the --layout file it writes (the same panels as an exported run).
`wavetele run --view` starts one beside the run, with its CPU in metrics.json.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args
from wavetele.kit.zenoh_args import add_zenoh_args

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "DEFAULT_RATE_HZ", "register"]

DEFAULT_PORT = 8765  # Foxglove's own default for a WebSocket connection
DEFAULT_HOST = "127.0.0.1"  # nothing leaves the machine unless asked (--host 0.0.0.0)
DEFAULT_RATE_HZ = 50.0  # as wavetele.view.feed's: one row per 20 ms station batch


def register(sub) -> None:
    p = sub.add_parser(
        "view",
        help="a live Foxglove WebSocket view of a running session",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"WebSocket port (0: any free one; default {DEFAULT_PORT})")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to bind (default {DEFAULT_HOST}: this machine only)")
    p.add_argument(
        "--rate-hz",
        type=float,
        default=DEFAULT_RATE_HZ,
        metavar="HZ",
        help=f"rows per second per station (and per netem direction and fate) sent to the viewer (default {DEFAULT_RATE_HZ:g})",
    )
    p.add_argument("--layout", type=Path, metavar="FILE", help="write the session's Foxglove layout here (import it in Foxglove)")
    p.add_argument(
        "--logs", type=Path, metavar="DIR", help="also send the lines of every DIR/*.log as foxglove.Log (wavetele run's logs/)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: at SIGINT/SIGTERM)")
    p.add_argument("--summary-json", type=Path, metavar="FILE", help="write the exit summary (counters) here")
    add_verbosity_args(p, quiet_help="no start and summary lines")
    add_zenoh_args(p)
    p.set_defaults(func=LazyCommand("wavetele.view.server:main"))
