"""``wavetele record``: write a session to MCAP, from a process of its own.

What it subscribes to: the stations' and netem's batches (``state/<role>``, ``netem/truth``: every
telemetry row, every wave packet as sent, every packet's fate, once each), ``meta/<role>`` and
netem's state; not the real-time wave keys, whose packets are already in the batches
(``--all-keys`` records those too, e.g. for a foreign stack). ``--include KEYEXPR`` subscribes to other
keys instead, ``--exclude KEYEXPR`` leaves keys out (both repeatable, as ros2 bag record's topics);
a key covered by two includes is stored once.

A separate process because writing from inside a 1 kHz loop stalled it by milliseconds
through the GIL (NOTES). The Zenoh callback only timestamps and copies into a bounded ring
allocated at start (``wavetele.recording.sample_ring``; overflow is counted, never blocks Zenoh); one
writer thread turns samples into MCAP messages (see ``wavetele.recording.layout``) and flushes about
once a second, which also closes the zstd chunk in progress, so a SIGKILL loses at most the last
second (``wavetele recover``).
The first ``meta/<role>`` of each process becomes an MCAP metadata record, the master's
scenario an attachment; liveliness changes are recorded as ``alive/<role>`` messages.

Readiness: the liveliness token ``alive/record`` appears once the subscriber is declared.
Live status: a query on ``wavetele/<session>/record/status`` returns JSON counters.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args
from wavetele.kit.zenoh_args import add_zenoh_args

__all__ = ["CHUNK_KIB", "FLUSH_S", "MIN_FREE_MIB", "QUEUE_MIB", "register"]

# the defaults of RecordConfig (what each one means: there)
QUEUE_MIB = 32.0
FLUSH_S = 1.0
CHUNK_KIB = 4096
MIN_FREE_MIB = 64.0


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record a session (its batches, meta and netem state) to an MCAP file",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        metavar="FILE",
        help="the MCAP file to write (one file; default: recordings/<session>-<time>.mcap)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing file")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: at SIGINT/SIGTERM)")
    p.add_argument(
        "--queue-mib",
        type=float,
        default=QUEUE_MIB,
        metavar="MIB",
        help=f"ring of samples waiting for the writer; more are dropped and counted (default {QUEUE_MIB:g})",
    )
    p.add_argument("--flush-s", type=float, default=FLUSH_S, metavar="S", help="flush period (what a kill loses)")
    p.add_argument("--chunk-kib", type=int, default=CHUNK_KIB, metavar="KIB", help="uncompressed chunk size")
    p.add_argument("--min-free-mib", type=float, default=MIN_FREE_MIB, metavar="MIB", help="free disk needed to start")
    add_verbosity_args(p, quiet_help="no start and summary lines")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run the recorder's threads SCHED_FIFO at priority N (needs root or CAP_SYS_NICE; default 0: off)",
    )
    keys = p.add_argument_group(
        "keys",
        textwrap.fill(
            "What is subscribed and stored, as ros2 bag record's topics: Zenoh key expressions below "
            "wavetele/<session>/ (taken whole if they start with wavetele/). Default: state/*, netem/*, meta/* and "
            "the liveliness tokens alive/*.",
            width=78,
        ),
    )
    which = keys.add_mutually_exclusive_group()
    which.add_argument(
        "-a",
        "--all-keys",
        action="store_true",
        help="record every key of the session, the wave packets on */sent and */recv too (default: the batches, "
        "meta and netem's state, which already hold every packet once); the same as --include '**'",
    )
    which.add_argument(
        "--include",
        action="append",
        default=[],
        metavar="KEYEXPR",
        help="subscribe to KEYEXPR instead of the default set, repeatable (e.g. --include 'state/*'); alive/* is then "
        "stored only if an include covers it",
    )
    keys.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="KEYEXPR",
        help="do not store keys KEYEXPR covers, repeatable (e.g. --exclude netem/state); meta/* is still read for the "
        "stop barrier (record_barrier) when excluded",
    )
    add_zenoh_args(p)
    p.set_defaults(func=LazyCommand("wavetele.recording.recorder:main"))
