"""``wavetele analyze FILE --out DIR``: the metrics and plots of a run, from its recording alone.

Builds the series ``wavetele sim`` makes (``wavetele.recording.series``) and writes the same
``metrics.json``, ``series.npz`` and ``overview.png``, plus what only a real run has:

* ``packets``: per direction, netem's per-copy truth (fates, loss, duplicates, applied delay,
  release lateness) and what the recorder saw (sent vs recv matched on seq: loss,
  duplicates, reordering, delay by receive times);
* ``loop``: per station, p50/p99/max of each loop statistic in µs (``late_us``, ``body_us``…)
  and of the tick interval, with histograms in ``loop_timing.png``;
* ``reidentification``: the forward delay identified offline by each estimator from the
  recorded stream, RMSE side by side with the slave's own (``online``); ``delay.png``.

The scenario is the one recorded with the run (``scenario.toml`` attachment) unless
``--scenario`` names another; with neither, the defaults.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args

__all__ = ["ESTIMATORS", "register"]

ESTIMATORS = ("correlation", "gcc-phat", "timestamp")  # the ones re-identification runs offline


def register(sub) -> None:
    p = sub.add_parser(
        "analyze",
        help="metrics, packet statistics, loop timing and offline delay identification of a recording",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", type=Path, help="an MCAP recording")
    p.add_argument(
        "-o", "--out", type=Path, metavar="DIR", help="output folder for its several files (default: out/analyze-<file stem>)"
    )
    p.add_argument("--scenario", help="scenario TOML or shipped name to use instead of the recorded one")
    p.add_argument("--estimators", nargs="+", choices=ESTIMATORS, default=list(ESTIMATORS), help="offline estimators to run")
    add_verbosity_args(p, quiet_help="no progress line")
    p.set_defaults(func=LazyCommand("wavetele.analysis.analyze:main"))
