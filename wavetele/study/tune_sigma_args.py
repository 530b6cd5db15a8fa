"""``wavetele tune-sigma``: measure, per delay level and trend, the σ that minimises tracking error.

For each delay level L and trend, the wave-integral mode with a fixed σ runs on a delay
that changes only in that direction, for every σ of the grid:

* rising  — a sawtooth around L: instantaneous rises of 2A every P seconds, slow linear falls
  (ramps leave Δ almost untouched — measured — so only the jumps matter);
* falling — its mirror image: slow rises, instantaneous drops;
* steady  — a constant L with Bernoulli loss (Δ then comes only from lost packets).

The σ with the smallest delay-aligned tracking RMSE wins among the runs that stay stable and
passive (a correction that makes the channel generate more than 0.01 J is disqualified:
eq. 19 injects wave energy, and too strong a σ turns the channel active); errors within 1 %
of the best are a tie, see :func:`choose_sigma`. The table of winners is the
schedule ``wave-integral-id`` interpolates (by identified delay) and picks a row from (by
the sign of the identified delay's trend). Runs in parallel over the machine's cores.
"""

from __future__ import annotations

import os
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args

__all__ = ["BASE", "DURATION_S", "register"]

BASE = "paper-fig9"  # the scenario whose plant and gains are tuned
DURATION_S = 40.0  # length of each run


def register(sub) -> None:
    p = sub.add_parser("tune-sigma", help="sweep σ per delay level and trend; write the σ schedule", description=__doc__)
    p.add_argument("--base", default=BASE, help="scenario whose plant and gains are used (default: paper-fig9)")
    p.add_argument("--levels", type=float, nargs="+", metavar="S", help="delay levels in seconds")
    p.add_argument("--sigmas", type=float, nargs="+", metavar="σ", help="σ grid")
    p.add_argument("--duration", type=float, default=DURATION_S, metavar="S", help="length of each run")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel processes (default: all cores)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=Path("out/sigma_schedule.json"),
        metavar="FILE",
        help="the schedule JSON to write (one file; default: out/sigma_schedule.json)",
    )
    add_verbosity_args(p)
    p.set_defaults(func=LazyCommand("wavetele.study.tune_sigma:main"))
