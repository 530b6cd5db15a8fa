"""A bare probe loop: the stations' pacing code with an empty body, to judge their timing against the machine.

The host steals CPU and preempts the guest, so a loop's absolute lateness says as much about the
day as about the loop. The probe runs beside the stations for the whole run, at their priority,
and its lateness is the yardstick: a station is judged by the ratio of its p99 and its late share
to the probe's. ``wavetele run`` starts it half a period after the stations' deadlines, so that it
does not queue behind them on two cores (it would measure the stack, not the machine). Run as ``python -m wavetele.kit.probe``; ``wavetele run`` starts one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wavetele.kit import strict_json
from wavetele.kit.cpu import own_cpu_seconds
from wavetele.kit.pacing import Pacer, SystemClock
from wavetele.kit.realtime import make_realtime
from wavetele.kit.shutdown import GracefulStop, stop_with_parent

__all__ = ["main", "run_probe"]


def run_probe(*, rate_hz: float, duration_s: float, start_at_ns: int | None, rt_priority: int) -> dict:
    """Pace an empty body for ``duration_s`` from ``start_at_ns`` (wall clock); returns the loop summary and CPU."""
    clock = SystemClock()
    period = round(1e9 / rate_hz)
    t0 = start_at_ns if start_at_ns is not None else clock.now_ns() + 100_000_000
    rt = make_realtime(rt_priority)
    pacer = Pacer(period, clock)
    with GracefulStop("probe") as stop:
        cpu0 = own_cpu_seconds()
        pacer.run(t0, lambda k, now: None, n_ticks=round(duration_s * rate_hz), should_stop=stop.is_set)
        cpu = own_cpu_seconds() - cpu0
    span = max(1e-9, pacer.stats.ticks / rate_hz)
    return {
        "role": "probe",
        "loop": pacer.stats.summary(),
        "cpu_cores": cpu / span,
        "scheduling": f"SCHED_FIFO {rt_priority}" if not rt else f"normal ({rt})",
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m wavetele.kit.probe", description=__doc__.split("\n\n")[0])
    p.add_argument("--rate-hz", type=float, default=1000.0, help="loop rate (default 1000)")
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="run this long (default 10 s)")
    p.add_argument("--start-at-ns", type=int, metavar="NS", help="wall-clock time (time.time_ns) of tick 0")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N", help="SCHED_FIFO priority (0: normal scheduling)")
    p.add_argument("--summary-json", type=Path, metavar="FILE", help="write the summary here (default: stdout)")
    args = p.parse_args(argv)
    stop_with_parent()  # started by ``wavetele run``: it stops when the run dies
    if args.rate_hz <= 0 or args.duration <= 0:
        p.error("--rate-hz and --duration must be positive")
    summary = run_probe(
        rate_hz=args.rate_hz, duration_s=args.duration, start_at_ns=args.start_at_ns, rt_priority=args.rt_priority
    )
    text = strict_json.dumps(summary)
    if args.summary_json:
        args.summary_json.write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
