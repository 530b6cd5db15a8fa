"""``wavetele soak``: a long run at 1 kHz with jitter and loss, watching memory, file growth and packet accounting.

Starts the same four processes as ``wavetele run`` (recorder, netem, slave, master; same
arguments, same rendezvous), but skips the analysis at the end (a 10-minute recording is not
what it is for). While it runs, every ``--sample-s`` seconds it reads each process's resident
memory (``VmRSS`` in ``/proc/<pid>/status``) and the size of ``run.mcap``. At the end:

* **memory**: per process, growth from the end of the warm-up (``--warmup-s``) to the end (median of
  the last 2 minutes' samples minus median of the first 2 minutes' after warm-up); must stay below
  ``--max-growth-mib`` (5 MiB); beside it the least-squares trend in MiB/min over all those samples;
* **file growth**: MiB per minute, and the final size;
* **accounting**, every count must match exactly: packets each station sent (its summary) =
  the recorded ``*/sent`` messages; packets netem delivered (its exit summary) = the recorded
  ``*/recv`` messages; netem's arrivals = what the sender sent; recorder queue drops = 0.

Writes ``soak.json``, ``rss.csv`` and ``recorder.csv`` (where the recorder's memory is, from its status:
backlog, Python blocks, the C heap in use / free / mapped, anonymous and file-backed pages) into
``--out`` and exits 1 when a bound or a count fails.
Not part of the test suite; ``--minutes 2`` for a short one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser(
        "soak",
        help="a long 1 kHz run with jitter and loss: memory, file growth, packet accounting",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--minutes", type=float, default=10.0, help="length of the run (default 10)")
    p.add_argument(
        "-o", "--out", type=Path, metavar="DIR", help="output folder for its several files (default: recordings/soak-<time>)"
    )
    p.add_argument("--rate-hz", type=float, default=1000.0, help="loop rate (default 1000)")
    p.add_argument("--delay-ms", type=float, default=20.0, help="one-way delay, each direction (default 20)")
    p.add_argument("--jitter-ms", type=float, default=2.0, help="uniform jitter half-width (default 2)")
    p.add_argument("--loss", type=float, default=0.01, help="Bernoulli loss probability (default 0.01)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--sample-s", type=float, default=5.0, help="memory sampling period (default 5)")
    p.add_argument(
        "--warmup-s", type=float, help="memory growth is measured after this (default: 20 %% of the run, at most 60 s)"
    )
    p.add_argument("--max-growth-mib", type=float, default=5.0, help="allowed growth per process after the warm-up (default 5)")
    add_verbosity_args(p)
    p.set_defaults(func=LazyCommand("wavetele.bench.soak:main"))
