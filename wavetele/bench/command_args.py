"""``wavetele bench``: the performance claims, measured side by side in one run.

Prints a table per section and writes everything to JSON. Medians of repeated blocks;
timings vary with the machine's load, so compare ratios within one run, not across runs.

Sections: ``id`` (delay-identification cost per tick: recursive O(L) update vs a full
re-correlation vs FFT; and each estimator at paper-fig9's settings, 1 joint beside 7), ``sim`` (simulator speed as a multiple of real time, at 1 and 7 DOF; and a wave packet's bytes and codec cost at 1 and 7 DOF), ``stack``
(the live stack's CPU against the transport's floor and the floor of the stack's shape, in rounds), ``loops``
(master and slave loop lateness at 1 kHz with netem and the recorder running, and the same
without the recorder), ``latency`` (one-way latency through the stack vs raw Zenoh),
``netem`` (release lateness and model cost), ``writer`` (the recorder's MCAP writer vs
mcap's), ``recorder`` (throughput limit, CPU per message), ``replay`` (timing error), ``study``
(runs per second and per-task overhead of the study's executors: this process, the process pool
it used before, a local Dask cluster, a TCP Dask cluster on 127.0.0.1; 1 and 2 workers).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.kit.lazy import LazyCommand

__all__ = ["SECTIONS", "register"]

SECTIONS = ("id", "sim", "stack", "loops", "latency", "netem", "writer", "recorder", "replay", "study")


def _at_least_one(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def register(sub) -> None:
    p = sub.add_parser("bench", help="measure the performance claims; print tables and write JSON", description=__doc__)
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    p.add_argument("--skip", nargs="+", choices=SECTIONS, default=[], help="skip these sections")
    p.add_argument("--seconds", type=float, default=20.0, help="length of each real-time measurement (default 20)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=Path("out/bench.json"),
        metavar="FILE",
        help="the JSON file to write (one file; default: out/bench.json)",
    )
    p.add_argument(
        "--old-tree",
        type=Path,
        metavar="DIR",
        help="stack: also run an older checkout (DIR with its own .venv) the same way, side by side",
    )
    p.add_argument(
        "--stack-rounds",
        type=_at_least_one,
        default=3,
        metavar="N",
        help="stack: rounds of every case one after another; each case's ratio to the same round's floor, the median "
        "of the rounds' (default 3: the host's noise moves a single pair by ±25 %%)",
    )
    p.add_argument("--study-runs", type=int, default=8, metavar="N", help="study: runs per block (default 8)")
    p.add_argument("--study-run-s", type=float, default=8.0, metavar="S", help="study: simulated length of each run (default 8)")
    p.add_argument(
        "--study-repeats", type=int, default=3, metavar="N", help="study: blocks per executor, interleaved (default 3)"
    )
    p.add_argument("--study-workers", type=int, nargs="+", default=[1, 2], metavar="N", help="study: worker counts (default 1 2)")
    p.set_defaults(func=LazyCommand("wavetele.bench.command:main"))
