"""``wavetele replay FILE``: publish recorded samples onto Zenoh again, with their original spacing.

Samples go out in log-time order (when the recorder received them) or publish-time order
(when their senders stamped them: ``--order publish``), at ``--rate`` × real time, each
at an absolute deadline (sleep until ~200 µs before, then spin: lateness never accumulates).
``--remap wavetele/run1/=wavetele/replay1/`` rewrites key prefixes so a replay never mixes
with live traffic; without it samples go out on their recorded keys (to drive a live
process). The recorder's own ``meta/record`` and an earlier replay's ``meta/replay`` are not
replayed; liveliness records (``alive/*``) only with ``--tokens``, which declares and
undeclares the recorded tokens at their times (a live slave only follows a master whose
token it sees). Wave keys use the control publisher
(real-time priority), everything else the data publisher.

``--start-paused`` declares every publisher, then waits for Enter (on a terminal) or a
SIGUSR1 (``kill -USR1 <pid>``, the pid is printed) before the first sample. The closing
report gives the achieved rate and the timing error (actual − deadline) p50/p99/max.

At the end, before its session closes (which would drop what still waits to be sent), the
replay publishes a final ``meta/replay`` record into each session it replayed into and waits
until that session's recorders confirm it (``wavetele.kit.record_barrier``; ``recorded`` in the report).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args
from wavetele.kit.zenoh_args import add_zenoh_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="publish a recording onto Zenoh again with its original timing",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", type=Path, help="an MCAP recording")
    p.add_argument("--order", choices=("log", "publish"), default="log", help="pace by receive (log) or sender (publish) times")
    # spelled as ros2 bag play (-r, -l, --start-offset, --playback-duration); the first spellings stay as aliases
    p.add_argument("-r", "--rate", type=float, default=1.0, metavar="FACTOR", help="speed factor (default 1 = real time)")
    p.add_argument(
        "--start-offset",
        "--start",
        dest="start",
        type=float,
        default=0.0,
        metavar="S",
        help="skip the first S seconds of the recording (alias: --start)",
    )
    p.add_argument(
        "--playback-duration",
        "--duration",
        dest="duration",
        type=float,
        metavar="S",
        help="replay S seconds of the recording (alias: --duration)",
    )
    p.add_argument("-l", "--loop", action="store_true", help="start over at the end, until stopped (-l is not --listen here)")
    p.add_argument(
        "--include",
        "--keys",
        dest="keys",
        action="append",
        default=[],
        metavar="GLOB",
        help="only keys matching GLOB, whole or below wavetele/<session>/ (repeatable; alias: --keys)",
    )
    p.add_argument("--exclude", action="append", default=[], metavar="GLOB", help="not keys matching GLOB (repeatable)")
    p.add_argument("--remap", action="append", default=[], metavar="FROM=TO", help="key prefix remap (repeatable)")
    p.add_argument("--tokens", action="store_true", help="recreate the recorded liveliness tokens (alive/*) at their times")
    p.add_argument("--start-paused", action="store_true", help="wait for Enter or SIGUSR1 before the first sample")
    p.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds for a subscriber on every key before starting",
    )
    p.add_argument("--report", type=Path, metavar="FILE", help="also write the closing report to FILE (one JSON file)")
    add_verbosity_args(p, quiet_help="only the closing report")
    add_zenoh_args(p, short_listen=False)  # -l is --loop, as in ros2 bag play
    p.set_defaults(func=LazyCommand("wavetele.recording.replay:main"))
