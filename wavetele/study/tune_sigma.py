"""``wavetele tune-sigma``: measure, per delay level and trend, the σ that minimises tracking error.

The command's description (its ``--help``) and flags: ``tune_sigma_args``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

from wavetele.common.metrics import compute_metrics
from wavetele.common.scenario import Scenario, apply_overrides, load_scenario
from wavetele.common.sigma import SigmaSchedule
from wavetele.kit.progress import Progress
from wavetele.sim.lockstep import simulate
from wavetele.study.tune_sigma_args import BASE, DURATION_S

__all__ = ["TuneSpec", "delay_profile", "tune"]

TRENDS = ("rising", "falling", "steady")
TIE = 0.01
PASSIVITY_TOLERANCE_J = 0.01  # eq. 19's correction must not turn the channel into an energy source


@dataclass(frozen=True)
class TuneSpec:
    base: str = BASE
    levels_s: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    sigmas: tuple[float, ...] = (-20.0, -10.0, -5.0, -2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 5.0)
    duration_s: float = DURATION_S
    jump_fraction: float = 0.1  # A = fraction × L (at most 0.5 s)
    period_s: float = 7.0
    loss: float = 0.05
    trend_threshold: float = 0.05


def delay_profile(level: float, trend: str, spec: TuneSpec) -> dict:
    """The TOML table of the delay used to tune σ for one level and trend."""
    if trend == "steady":
        return {"kind": "constant", "value_s": level}
    a = min(0.5, spec.jump_fraction * level)
    lo, hi = level - a, level + a
    points = []
    t = 0.0
    while t <= spec.duration_s + spec.period_s:
        start, end = (lo, hi) if trend == "falling" else (hi, lo)  # value right after the jump, before the next
        points += [[t, start], [t + spec.period_s - 1e-3, end]]
        t += spec.period_s
    return {"kind": "piecewise-linear", "points": points}


def _scenario(spec: TuneSpec, level: float, trend: str, sigma: float) -> Scenario:
    sc = load_scenario(spec.base)
    delay = delay_profile(level, trend, spec)
    overrides = ["control.mode='wave-integral'", f"control.sigma={sigma}", f"run.duration_s={spec.duration_s}"]
    sc = apply_overrides(sc, overrides)
    from wavetele.common.config import replace_path

    for d in ("forward", "backward"):
        sc = replace_path(sc, f"network.{d}.delay", delay)
        if trend == "steady":
            sc = replace_path(sc, f"network.{d}.loss", {"kind": "bernoulli", "p": spec.loss})
    return sc


def _one(job: tuple[TuneSpec, float, str, float]) -> tuple[float, str, float, float]:
    spec, level, trend, sigma = job
    sc = _scenario(spec, level, trend, sigma)
    r = simulate(sc)
    m = compute_metrics(
        r.series, mode=sc.control.mode, max_position_m=sc.stability.max_position_m, growth_ratio=sc.stability.growth_ratio
    )
    passive = m["channel_energy_min"] >= -PASSIVITY_TOLERANCE_J
    return level, trend, sigma, m["tracking_rmse"] if m["stable"] and passive else float("inf")


def tune(spec: TuneSpec, *, workers: int, progress: Progress | None = None) -> tuple[SigmaSchedule, list[tuple]]:
    jobs = [(spec, L, tr, s) for L in spec.levels_s for tr in TRENDS for s in spec.sigmas]
    results = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as ex:
        for i, res in enumerate(ex.map(_one, jobs, chunksize=1)):
            results.append(res)
            if progress:
                progress((i + 1) / len(jobs))
    best = {(L, tr): choose_sigma(results, L, tr) for L in spec.levels_s for tr in TRENDS}
    schedule = SigmaSchedule(
        levels_s=spec.levels_s,
        rising=tuple(best[(L, "rising")] for L in spec.levels_s),
        falling=tuple(best[(L, "falling")] for L in spec.levels_s),
        steady=tuple(best[(L, "steady")] for L in spec.levels_s),
        trend_threshold=spec.trend_threshold,
        sigma_min=min(spec.sigmas),
        sigma_max=max(spec.sigmas),
        produced_by=(
            f"wavetele tune-sigma (base {spec.base}, {spec.duration_s:g} s runs, σ grid {list(spec.sigmas)}, "
            f"jumps ±{spec.jump_fraction:g}·L ≤ 0.5 s every {spec.period_s:g} s, steady with {spec.loss:g} loss), "
            f"{time.strftime('%Y-%m-%d')}"
        ),
    )
    return schedule, results


def choose_sigma(results: list[tuple[float, str, float, float]], level: float, trend: str) -> float:
    """The winner of one cell of the table.

    Errors within ``TIE`` of the best are a tie (differences that small are noise). Ties are
    broken by the mean relative error over all trends of the level: the trend is judged from
    the identified delay, which lags the true one (a jump nobody saw yet looks "steady"), so a
    cell that cannot tell σ values apart should take the value that serves its neighbours.
    Remaining ties go to the smallest |σ|.
    """
    at_level = [(t, s, e) for lv, t, s, e in results if lv == level]
    floor = {t: min(e for tt, _, e in at_level if tt == t) for t in TRENDS}
    if math.isinf(floor[trend]):
        return 0.0  # no σ kept this case stable and passive: do not correct at all
    cell = [(s, e) for t, s, e in at_level if t == trend]
    tied = [s for s, e in cell if e <= floor[trend] * (1 + TIE)]

    def spread(sigma: float) -> float:
        return sum(e / floor[t] if math.isfinite(floor[t]) else 1.0 for t, s, e in at_level if s == sigma) / len(TRENDS)

    return min(tied, key=lambda sg: (round(spread(sg), 6), abs(sg)))


def main(args: argparse.Namespace) -> int:
    spec = TuneSpec(
        base=args.base,
        levels_s=tuple(args.levels) if args.levels else TuneSpec.levels_s,
        sigmas=tuple(args.sigmas) if args.sigmas else TuneSpec.sigmas,
        duration_s=args.duration,
    )
    load_scenario(spec.base)  # fail early on a bad base
    schedule, results = tune(spec, workers=args.workers, progress=Progress("tune-sigma", enabled=not args.quiet))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    doc = schedule.to_json()
    doc["runs"] = [
        {"level_s": L, "trend": t, "sigma": s, "tracking_rmse": e if e != float("inf") else None} for L, t, s, e in results
    ]
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"{'level [s]':>10} {'rising':>8} {'falling':>8} {'steady':>8}")
    for i, L in enumerate(schedule.levels_s):
        print(f"{L:10g} {schedule.rising[i]:8g} {schedule.falling[i]:8g} {schedule.steady[i]:8g}")
    print(f"wrote {args.out} (use it with control.sigma_schedule, or copy it to common/data/sigma_schedule.json)")
    return 0
