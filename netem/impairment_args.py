"""The one-line impairment flags in tc-netem's words (``--delay 50ms 5ms --loss 1%``), without importing the model.

Light on purpose: ``wavetele netem`` and ``wavetele run`` build their parsers from this module, so
``--help`` stays fast; :mod:`wavetele.netem.tc_words` reads the words into the same
``[network]`` model as the TOML (what maps to what: there, and docs/netem.md).
"""

from __future__ import annotations

import argparse
import textwrap

__all__ = ["IMPAIRMENT_FLAGS", "add_impairment_args"]

# flag → argparse dest; the order in which they are applied (later ones never touch earlier fields)
IMPAIRMENT_FLAGS = {
    "--delay": "tc_delay",
    "--loss": "tc_loss",
    "--duplicate": "tc_duplicate",
    "--rate": "tc_rate",
    "--limit": "tc_limit",
    "--ordering": "tc_ordering",
    "--reorder": "tc_reorder",
    "--corrupt": "tc_corrupt",
}


def add_impairment_args(p: argparse.ArgumentParser, *, base: str) -> None:
    """The impairment flags; ``base`` names what they apply on top of (in the group's description)."""
    g = p.add_argument_group(
        "impairments in one line (tc-netem's words)",
        textwrap.fill(
            f"As `tc qdisc … netem`, one flag per clause, applied on top of {base} to both directions "
            "(or --direction); each flag sets exactly the fields the same TOML would. Times need their unit "
            "(s, ms, us, ns: tc reads a bare number as µs), percentages their % sign (tc reads a bare number as a "
            "percent, the TOML as a probability), rates their unit (bit, kbit, mbit, gbit, kibit, …; bps, kbps, "
            "mbps are BYTES per second, as in tc). See docs/netem.md for the mapping.",
            width=78,
        ),
    )
    g.add_argument(
        "--delay",
        dest="tc_delay",
        nargs="+",
        metavar=("TIME", "JITTER"),
        help="TIME [JITTER [CORRELATION%%]] [distribution uniform|normal|pareto|paretonormal]: delay = constant "
        "TIME; JITTER is jitter.jitter_s, uniform on ±JITTER without a distribution (as tc without a table), the "
        "standard deviation with one; CORRELATION%% is jitter.correlation (tc's weight of the previous draw becomes "
        "the lag-1 correlation of a Gaussian copula: the law itself is kept). No JITTER: no jitter",
    )
    g.add_argument(
        "--loss",
        dest="tc_loss",
        nargs="+",
        metavar=("[random] P%", "ARGS"),
        help="[random] P%%: loss bernoulli p; gemodel P%% [R%% [1-H%% [1-K%%]]]: gilbert-elliott p, r (default "
        "100%% − P, as tc), loss_in_bad (default 100%%), loss_in_good (default 0); state P13%% [P31%% [P32%% [P23%% "
        "[P14%%]]]]: 4-state, tc's defaults. Refused: a correlation on random loss, ecn",
    )
    g.add_argument(
        "--duplicate",
        dest="tc_duplicate",
        metavar="P%",
        nargs="+",
        help="P%%: duplicate (the copy gets its own jitter); a correlation is refused",
    )
    g.add_argument(
        "--rate",
        dest="tc_rate",
        nargs="+",
        metavar=("RATE", "OVERHEAD"),
        help="RATE [PACKETOVERHEAD]: rate_bps and overhead_bytes (≥ 0); tc's CELLSIZE and CELLOVERHEAD are refused",
    )
    g.add_argument("--limit", dest="tc_limit", metavar="PACKETS", help="PACKETS: queue_packets (tc's limit)")
    g.add_argument(
        "--ordering",
        dest="tc_ordering",
        choices=("fifo", "free"),
        help="ordering: fifo (default) or free; tc reorders jittered packets, as 'free' does here",
    )
    g.add_argument(
        "--reorder",
        dest="tc_reorder",
        nargs="+",
        metavar="ARG",
        help="refused: tc's reorder sends a share of packets without the delay, which this model has no law for; "
        "jitter with --ordering free reorders",
    )
    g.add_argument("--corrupt", dest="tc_corrupt", nargs="+", metavar="ARG", help="refused: the link model never changes bytes")
    g.add_argument(
        "--direction",
        dest="tc_direction",
        choices=("both", "forward", "backward"),
        default="both",
        help="which direction the flags above change: forward is master → slave (default: both)",
    )
