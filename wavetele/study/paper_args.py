"""``wavetele paper``: reproduce the paper's Fig. 2–7 and 9 and set its claims beside our numbers.

Every figure runs a shipped scenario (``common/scenarios/paper-fig*.toml``: one plant for
all figures, only mode and delay differ) in the lockstep simulator; Fig. 5 is a channel-only
experiment (a sine through the network model). ``paper.md`` lists, per figure, the paper's
claim, the measured numbers, the objective criterion used and whether they agree.
"""

from __future__ import annotations

import os
from pathlib import Path

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.log_args import add_verbosity_args

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's figures and write paper.md", description=__doc__)
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=Path("out/paper"),
        metavar="DIR",
        help="output folder for paper.md and its figures (default: out/paper)",
    )
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel simulations (default: all cores)")
    add_verbosity_args(p)
    p.set_defaults(func=LazyCommand("wavetele.study.paper:main"))
