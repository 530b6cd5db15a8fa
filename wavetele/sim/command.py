"""``wavetele sim``: run a scenario in the deterministic lockstep simulator (its flags: ``command_args``)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from wavetele.analysis.runfiles import headline_json, write_outputs
from wavetele.common.scenario import scenario_from_args
from wavetele.kit.progress import Progress
from wavetele.sim.lockstep import simulate

__all__ = ["run_cli"]


def run_cli(args: argparse.Namespace) -> int:
    sc = scenario_from_args(args.scenario, mode=args.mode, duration_s=args.duration, overrides=args.set)
    out = args.out or Path("out") / f"sim-{sc.run.name}-{sc.control.mode}"
    progress = Progress(f"sim {sc.run.name}", enabled=not args.quiet)
    t0 = time.perf_counter()
    result = simulate(sc, progress=progress)
    elapsed = time.perf_counter() - t0
    progress.done()
    metrics = write_outputs(
        out, sc, result.series, {"wall_s": elapsed, "speed_x_realtime": sc.run.duration_s / elapsed, "packets": result.packets}
    )
    print(headline_json(metrics))
    print(f"wrote {out}/metrics.json, series.npz, overview.png ({sc.run.duration_s / elapsed:.0f}× real time)")
    return 0
