"""``wavetele netem``: the network-impairment proxy between each direction's sent and recv keys.

Every packet on a source key goes through its direction's link model and leaves, byte for
byte, on the target key at its due time; one truth record per packet copy goes to
``netem/truth``. The configuration can be read and changed while running through the
``netem/control`` queryable (``--get-config``, ``--set JSON``).

The impairments come from a scenario's ``[network]`` (``--scenario``), a network TOML
(``--config``), or tc-netem's words in one line, alone or on top of either:
``wavetele netem --delay 50ms 5ms 25% --loss 1% --rate 1mbit`` (the mapping: docs/netem.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wavetele.netem.impairment_args import add_impairment_args

from wavetele.kit.lazy import LazyCommand
from wavetele.kit.zenoh_args import add_zenoh_args

__all__ = ["POLL_MIN_US", "POLL_US", "SPIN_US", "SWITCH_INTERVAL_US", "register"]

# The release thread is the only busy Python thread; the once-a-second report and the control
# queryable can hold the GIL against it for this long at a time (Python's default: 5 ms).
SWITCH_INTERVAL_US = 100.0
# no spinning by default: a 300 µs spin before each release cost about half a core on two cores (NOTES,
# issue 13), starving the recorder; the release thread sleeps to each due time on CLOCK_MONOTONIC instead
SPIN_US = 0.0
# arrivals are taken every half of the shortest lead (due − arrival) of the last packets, within these bounds: a due
# time is computed from Zenoh's ingress stamp, so taking a packet later costs nothing unless its due time has passed;
# measured (2026-12-21, paper-fig9): a fixed 500 µs cost netem 0.37–0.48 cores, 2 ms 0.28–0.31
POLL_MIN_US = 200.0
POLL_US = 2000.0


def register(sub) -> None:
    p = sub.add_parser(
        "netem",
        help="network-impairment proxy between the sent and recv keys",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="FILE", help="take the [network] table of this scenario (file or shipped name)")
    src.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="a TOML file whose top level is a network config (seed, [forward], [backward]); no -c: in Zenoh's "
        "examples -c is the Zenoh configuration, --zenoh-config here",
    )
    p.add_argument("--seed", type=int, help="override the seed of every random stream")
    add_impairment_args(p, base="--scenario or --config (or an unimpaired link)")
    p.add_argument(
        "--pair",
        action="append",
        metavar="DIR:FROM=TO",
        help="route key FROM through direction DIR (forward|backward) to key TO, repeatable; replaces the default "
        "forward:<base>/m2s/sent=<base>/m2s/recv and backward:<base>/s2m/sent=<base>/s2m/recv",
    )
    p.add_argument(
        "--epoch-ns",
        type=int,
        metavar="N",
        help="wall-clock time (time.time_ns()) of t = 0 of the delay profiles (default: start)",
    )
    p.add_argument(
        "--max-bytes", type=int, default=65536, metavar="N", help="drop larger payloads (fate too-large; default: 65536)"
    )
    p.add_argument(
        "--drain",
        action="store_true",
        help="at stop, release in-flight packets at their due time (default: drop them, fate shutdown)",
    )
    p.add_argument(
        "--spin-us",
        type=float,
        default=SPIN_US,
        metavar="US",
        help=f"spin this long before each due time instead of sleeping to it (default: {SPIN_US:g}, no spinning)",
    )
    p.add_argument("--summary-json", type=Path, metavar="FILE", help="also write the exit summary as JSON")
    p.add_argument(
        "--poll-us",
        type=float,
        default=POLL_US,
        metavar="US",
        help=f"take arrivals from Zenoh at least this often (default: {POLL_US:g}); more often when packets are due "
        f"sooner: every half of the shortest lead (due − arrival) among the last packets, down to {POLL_MIN_US:g}",
    )
    p.add_argument(
        "--switch-interval-us",
        type=float,
        default=SWITCH_INTERVAL_US,
        metavar="US",
        help=f"Python's GIL switch interval while running (default: {SWITCH_INTERVAL_US:g})",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run the release thread SCHED_FIFO at priority N (1-99; needs root or CAP_SYS_NICE; default: 0, off)",
    )
    client = p.add_argument_group("client (talk to a running proxy instead of being one)").add_mutually_exclusive_group()
    client.add_argument("--get-config", action="store_true", help="print the running proxy's configuration as JSON")
    client.add_argument(
        "--set", metavar="JSON", help='apply a partial update, e.g. \'{"forward": {"loss": {"kind": "bernoulli", "p": 0.1}}}\''
    )
    add_zenoh_args(p)
    p.set_defaults(func=LazyCommand("wavetele.netem.proxy:run_cli"))
