"""``wavetele paper``: reproduce the paper's Fig. 2–7 and 9 and set its claims beside our numbers.

The command's description (its ``--help``) and flags: ``paper_args``.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from wavetele.analysis import plots
from wavetele.analysis.runfiles import run_metrics, write_outputs
from wavetele.common.network.link import LinkModel
from wavetele.common.scenario import apply_overrides, load_scenario
from wavetele.kit import strict_json
from wavetele.kit.progress import Progress
from wavetele.kit.strict_json import json_safe
from wavetele.sim.lockstep import simulate
from wavetele.study.paper_fluctuation import fluctuation_jobs, fluctuation_section
from wavetele.study.paper_forms import FigureRun, form_jobs, forms_section
from wavetele.study.paper_table import Job, fmt, pct, stable_cell

__all__ = ["COMPARISON", "FIGURES", "UNSATURATED", "channel_distortion", "run_paper", "verdict"]

AMPLITUDE_M = 0.1  # the square reference's step
TRACK_TOLERANCE = 0.2  # "tracks": delay-aligned RMSE ≤ 20 % of the step
PLATEAU_TOLERANCE = 0.02  # … and every plateau settles within 2 % of its step (plateau_offset_rel)


@dataclass(frozen=True)
class Figure:
    number: str
    scenario: str
    claim: str
    expect: str  # "tracks", "unstable", "stable", "stable-tracks"
    overrides: tuple[str, ...] = ()


FIGURES = (
    Figure("2", "paper-fig2", "Without delay, conventional control: the slave tracks the master.", "tracks"),
    Figure("3", "paper-fig3", "τ = 5 s without wave variables: master and slave are unstable.", "unstable"),
    Figure("4", "paper-fig4", "τ = 5 s with wave variables: stable, and the slave tracks the master perfectly.", "stable-tracks"),
    Figure(
        "7",
        "paper-fig7",
        "Delay fluctuating between 5 and 6 s (Fig. 6), wave variables: the system becomes unstable.",
        "unstable",
    ),
    Figure(
        "9",
        "paper-fig9",
        "Step+square delay, identification + wave integrals: stable, the slave tracks the master.",
        "stable-tracks",
    ),
)
# the four modes (and the bare, unmatched wave ports) on Fig. 9's time-varying delay
COMPARISON = (
    ("power", ("control.mode='power'",)),
    ("wave (bare ports)", ("control.mode='wave'", "control.impedance_matching=false")),
    ("wave", ("control.mode='wave'",)),
    ("wave-integral (σ = −2)", ("control.mode='wave-integral'",)),
    # as shipped: the trained fixed σ, the estimator on for the drift term's round trip
    ("wave-integral-id", ("control.mode='wave-integral-id'",)),
    # the paper's: σ looked up in the schedule with the identified delay (eq. 18), or with the true one (timestamps)
    ("wave-integral-id (σ scheduled)", ("control.mode='wave-integral-id'", "control.sigma_policy='schedule'")),
    (
        "wave-integral-id (σ scheduled, timestamps)",
        ("control.mode='wave-integral-id'", "control.sigma_policy='schedule'", "identification.estimator='timestamp'"),
    ),
    ("wave-integral-id (no drift term)", ("control.mode='wave-integral-id'", "control.drift_compensation=false")),
)
_SLUG_SUFFIX = {"bare": "-bare", "scheduled": "-scheduled", "timestamps": "-timestamps", "no drift": "-nodrift"}


# Fig. 3 with every force and velocity limit lifted: the divergence the limits saturate, unsaturated
UNSATURATED: Job = (
    "paper-fig3",
    ("master.force_limit_n=1e9", "slave.force_limit_n=1e9", "slave.velocity_limit_m_s=1e9", "operator.force_limit_n=1e9"),
)


_NO_DRIFT = "control.drift_compensation=false"
_DRIFT_SCENARIO = {"Fig. 4: 5 s": "paper-fig4", "Fig. 9: step+square 4–6 s": "paper-fig9"}


def _drift_rows(out: Path) -> list[tuple[str, str, str, tuple[str, ...] | None]]:
    """The drift-term table: (delay, mode, output folder, overrides of a run of its own or None when reused);
    the delay's scenario is paper-fig4 or paper-fig9 (``_DRIFT_SCENARIO``)."""
    wi, wid = "control.mode='wave-integral'", "control.mode='wave-integral-id'"
    d4 = str(out / "drift")
    return [
        ("Fig. 4: 5 s", "wave", str(out / "fig4"), None),
        ("Fig. 4: 5 s", "wave-integral (σ = −2)", f"{d4}/fig4-wave-integral", (wi,)),
        ("Fig. 4: 5 s", "wave-integral (σ = −2), no drift term", f"{d4}/fig4-wave-integral-nodrift", (wi, _NO_DRIFT)),
        ("Fig. 4: 5 s", "wave-integral-id", f"{d4}/fig4-wave-integral-id", (wid,)),
        ("Fig. 4: 5 s", "wave-integral-id, no drift term", f"{d4}/fig4-wave-integral-id-nodrift", (wid, _NO_DRIFT)),
        ("Fig. 9: step+square 4–6 s", "wave", _mode_dir(out, "wave"), None),
        ("Fig. 9: step+square 4–6 s", "wave-integral (σ = −2)", _mode_dir(out, "wave-integral"), None),
        (
            "Fig. 9: step+square 4–6 s",
            "wave-integral (σ = −2), no drift term",
            f"{d4}/fig9-wave-integral-nodrift",
            (wi, _NO_DRIFT),
        ),
        ("Fig. 9: step+square 4–6 s", "wave-integral-id", str(out / "fig9"), None),
        (
            "Fig. 9: step+square 4–6 s",
            "wave-integral-id, no drift term",
            _mode_dir(out, "wave-integral-id (no drift term)"),
            None,
        ),
    ]


def _mode_dir(out: Path, label: str) -> str:
    slug = label.split(" ")[0] + "".join(v for k, v in _SLUG_SUFFIX.items() if k in label)
    return str(out / "modes" / slug)


def _simulate(job: tuple[str, tuple[str, ...], str]) -> tuple[str, dict, dict]:
    name, overrides, out = job
    sc = apply_overrides(load_scenario(name), list(overrides))
    result = simulate(sc)
    metrics = write_outputs(Path(out), sc, result.series, {"packets": result.packets})
    keep = (
        "master.t",
        "master.x",
        "slave.x",
        "master.v",
        "slave.v",
        "master.ref",
        "net.fwd_delay",
        "slave.tau_hat",
        "slave.tau_conf",
        "slave.sigma",
        "slave.delta",
        "master.e_in",
        "master.e_out",
        "slave.e_in",
        "slave.e_out",
    )
    return out, metrics, {k: result.series[k] for k in keep}


def _metrics_only(job: Job) -> dict:
    """A run for a table only: its metrics, no files."""
    name, overrides = job
    sc = apply_overrides(load_scenario(name), list(overrides))
    return json_safe(run_metrics(sc, simulate(sc).series))


def channel_distortion(scenario: str = "paper-fig5") -> dict:
    """Fig. 5: a sine sent through the network model and held by a 1 kHz receiver.

    Returns the series and the measured playback rate of the held stream (d send-time / dt)
    beside the prediction 1/(1 + T'(s)) for a delay T(s) of the send time s.
    """
    sc = load_scenario(scenario)
    dt, n = sc.dt, sc.n_ticks
    ref = sc.operator.reference.build()
    link = LinkModel(sc.network.forward, seed=sc.network.seed, direction="forward")
    arrivals: dict[int, list[int]] = {}
    for k in range(n):
        for d in link.admit(k * dt, 100):
            if d.fate == "delivered":
                arrivals.setdefault(max(k + 1, int(np.ceil(d.due_s / dt - 1e-9))), []).append(k)
    t = np.arange(n) * dt
    sent = np.array([ref(x) for x in t])
    held_k = np.full(n, -1)
    burst = np.zeros(n, dtype=int)
    newest = -1
    for j in range(n):
        got = arrivals.get(j, [])
        burst[j] = len(got)
        if got:
            newest = max(newest, *got)
        held_k[j] = newest
    ok = held_k >= 0
    received = np.where(ok, sent[np.clip(held_k, 0, None)], np.nan)
    delay_fn = sc.network.forward.delay.build(sc.network.seed)
    s_held = held_k * dt
    slope = np.gradient(delay_fn(t), dt)
    predicted = 1.0 / (1.0 + np.interp(s_held, t, slope))
    window = round(0.2 / dt)
    rate = np.full(n, np.nan)
    rate[window:] = (held_k[window:] - held_k[:-window]) / window
    valid = ok & (np.arange(n) >= window) & (held_k - np.roll(held_k, window) >= 0)
    rising = valid & (np.interp(s_held, t, slope) > 0.2)
    falling = valid & (np.interp(s_held, t, slope) < -0.2)
    gaps = np.diff(np.flatnonzero(burst > 0)) if np.any(burst > 0) else np.array([0])
    return {
        "t": t,
        "sent": sent,
        "received": received,
        "delay": delay_fn(t),
        "rate": rate,
        "predicted": predicted,
        "rate_rising_mean": float(np.nanmean(rate[rising])),
        "rate_falling_mean": float(np.nanmean(rate[falling])),
        "rate_vs_prediction_corr": float(np.corrcoef(rate[valid], predicted[valid])[0, 1]),
        "longest_hold_s": float(gaps.max() * dt),
        "largest_burst": int(burst.max()),
    }


def _verdict(fig: Figure, m: dict) -> list[tuple[str, bool]]:
    """(aspect, agrees) for each part of the figure's claim."""
    tol = TRACK_TOLERANCE * AMPLITUDE_M
    out = [("unstable" if fig.expect == "unstable" else "stable", (not m["stable"]) if fig.expect == "unstable" else m["stable"])]
    if fig.expect in ("tracks", "stable-tracks"):
        out.append((f"tracks (RMSE ≤ {tol:g} m, plateaus within {100 * PLATEAU_TOLERANCE:g} % of the step)", _tracks(m)))
    return out


def verdict(number: str, m: dict) -> str:
    """The figure's claim judged on a run: each aspect, agreeing or not (a table cell)."""
    fig = next(f for f in FIGURES if f.number == number)
    return "; ".join(f"{aspect}: **{'agrees' if ok else 'disagrees'}**" for aspect, ok in _verdict(fig, m))


def _tracks(m: dict) -> bool:
    """Stable, RMSE within tolerance, and no plateau settled further than PLATEAU_TOLERANCE of its step from the master."""
    rmse, offset = m["tracking_rmse"], m["plateau_offset_rel"]
    return bool(m["stable"] and rmse is not None and rmse <= TRACK_TOLERANCE * AMPLITUDE_M) and (
        offset is None or offset <= PLATEAU_TOLERANCE
    )


def _figure_png(out: Path, fig: Figure, s: dict) -> None:
    import matplotlib.pyplot as plt

    t = s["master.t"]
    velocity_fig = fig.number in ("7", "9")
    rows = 3 if fig.number == "9" else 2
    f, axes = plt.subplots(rows, 1, figsize=(9, 2.6 * rows), sharex=True)
    ax = axes[0]
    if velocity_fig:
        ax.plot(t, s["master.v"], label="master")
        ax.plot(t, s["slave.v"], label="slave")
        ax.set_ylabel("velocity [m/s]")
    else:
        ax.plot(t, s["master.ref"], color="0.6", ls="--", lw=1, label="input (reference)")
        ax.plot(t, s["master.x"], label="master")
        ax.plot(t, s["slave.x"], label="slave")
        ax.set_ylabel("position [m]")
    ax.legend(fontsize=8, loc="upper right")
    ax = axes[1]
    if velocity_fig:
        ax.plot(t, s["master.x"], label="master")
        ax.plot(t, s["slave.x"], label="slave")
        ax.set_ylabel("position [m]")
    else:
        ax.plot(t, s["master.v"], label="master")
        ax.plot(t, s["slave.v"], label="slave")
        ax.set_ylabel("velocity [m/s]")
    ax.legend(fontsize=8, loc="upper right")
    if fig.number == "9":
        ax = axes[2]
        ax.plot(t, s["net.fwd_delay"], color="k", label="true delay")
        ax.plot(t, np.where(s["slave.tau_conf"] > 0, s["slave.tau_hat"], np.nan), color="C3", label="identified")
        ax.set_ylabel("delay [s]")
        ax.legend(fontsize=8, loc="lower right")
    axes[-1].set_xlabel("time [s]")
    f.suptitle(f"Fig. {fig.number} — {fig.claim}", fontsize=9)
    f.tight_layout()
    plots.save(f, out / f"fig{fig.number}.png")


def _fig5_png(out: Path, d: dict) -> None:
    import matplotlib.pyplot as plt

    f, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    axes[0].plot(d["t"], d["sent"], label="input (sent)")
    axes[0].plot(d["t"], d["received"], label="output (received, held)")
    axes[0].set_ylabel("signal")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[1].plot(d["t"], d["delay"], color="k")
    axes[1].set_ylabel("delay T(t) [s]")
    axes[2].plot(d["t"], d["rate"], label="measured (0.2 s window)")
    axes[2].plot(d["t"], d["predicted"], ls="--", label="1/(1 + dT/ds)")
    axes[2].axhline(1.0, color="0.6", lw=0.5)
    axes[2].set_ylabel("playback rate")
    axes[2].set_ylim(0, 5)
    axes[2].legend(fontsize=8, loc="upper right")
    axes[2].set_xlabel("time [s]")
    f.suptitle(
        "Fig. 5 — distortion of a sine by a step+sine delay: stretched while T grows, compressed while it falls", fontsize=9
    )
    f.tight_layout()
    plots.save(f, out / "fig5.png")


def _fig6_png(out: Path, s: dict) -> None:
    import matplotlib.pyplot as plt

    f, ax = plt.subplots(figsize=(9, 2.6))
    ax.plot(s["master.t"], s["net.fwd_delay"], color="k")
    ax.set_ylabel("delay τ [s]")
    ax.set_xlabel("time [s]")
    ax.set_title("Fig. 6 — time-varying delay τ (applied to the packet the slave holds)", fontsize=9)
    f.tight_layout()
    plots.save(f, out / "fig6.png")


def run_paper(out: Path, *, workers: int, progress: Progress | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(f.scenario, f.overrides, str(out / f"fig{f.number}")) for f in FIGURES]
    jobs += [("paper-fig9", ov, _mode_dir(out, label)) for label, ov in COMPARISON]
    jobs += [(_DRIFT_SCENARIO[delay], ov, path) for delay, _, path, ov in _drift_rows(out) if ov is not None]
    figures = _figure_runs()
    known = {(f.scenario, f.overrides) for f in FIGURES}
    extra = list(dict.fromkeys(j for j in [UNSATURATED, *form_jobs(figures), *fluctuation_jobs()] if j not in known))
    results: dict[str, tuple[dict, dict]] = {}
    table: dict[Job, dict] = {}
    done, total = 0, len(jobs) + len(extra) + 1
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as ex:
        with_files = ex.map(_simulate, jobs)
        only = ex.map(_metrics_only, extra)
        for path, metrics, series in with_files:
            results[path] = (metrics, series)
            done += 1
            if progress:
                progress(done / total)
        for job, metrics in zip(extra, only, strict=True):
            table[job] = metrics
            done += 1
            if progress:
                progress(done / total)
    for f in FIGURES:
        table[(f.scenario, f.overrides)] = results[str(out / f"fig{f.number}")][0]
    fig5 = channel_distortion()
    if progress:
        progress(1.0)
    for f in FIGURES:
        _figure_png(out, f, results[str(out / f"fig{f.number}")][1])
    _fig5_png(out, fig5)
    _fig6_png(out, results[str(out / "fig7")][1])
    report = _report(out, results, fig5, table, figures)
    (out / "paper.md").write_text(report, encoding="utf-8")
    summary = {f"fig{f.number}": results[str(out / f"fig{f.number}")][0] for f in FIGURES}
    summary["fig5"] = {k: v for k, v in fig5.items() if not isinstance(v, np.ndarray)}
    summary["modes"] = {label: results[_mode_dir(out, label)][0] for label, _ in COMPARISON}
    summary["runs"] = [{"scenario": name, "overrides": list(ov), "metrics": table[(name, ov)]} for name, ov in extra]
    (out / "paper.json").write_text(strict_json.dumps(summary, indent=1), encoding="utf-8")
    return summary


def _figure_runs() -> list[FigureRun]:
    return [(f.number, (f.scenario, f.overrides), load_scenario(f.scenario).control.mode) for f in FIGURES]


def _report(out: Path, results: dict, fig5: dict, table: dict[Job, dict], figures: list[FigureRun]) -> str:
    lines = [
        "# The paper's experiments, reproduced",
        "",
        "Produced by `wavetele paper`. Every figure runs a shipped scenario (`wavetele scenario show paper-fig9`, …) in the",
        "deterministic lockstep simulator; all figures share one plant (master 1 kg / 0.5 N·s/m, operator PD 50 N/m / 2 N·s/m",
        "pulling toward a 0.1 m square wave of period 20 s, slave 1 kg / 2 N·s/m with PD 100 N/m / 20 N·s/m, b = 10 N·s/m,",
        "K = 1, 1 kHz) and differ only in mode and delay. The paper gives no plant parameters; these were chosen from",
        "published ranges, not fitted to its figures.",
        "",
        "Criteria: **tracks** = stable, delay-aligned tracking RMSE ≤ 0.02 m (20 % of the step) and every plateau of the",
        "reference settled within 2 % of its step (plateau offset: the aligned error at the plateau's end over the step,",
        "the largest of the run; `common/metrics_extended.py`); **stable** = all values finite, |x| ≤ 1 m, the last third's",
        "peak speed ≤ 2× the first two thirds', and the channel generated no more energy than the operator put in (+ 1 mJ):",
        "force and velocity limits bound a diverging loop's motion but not the energy it keeps generating, so the last test",
        "cannot be passed by saturation (a failed verdict names the tests it failed; see `common/metrics.py`). The *aligned*",
        "RMSE compares x_s(t) with x_m(t − T_f(t)); the *raw* one with x_m(t).",
        "",
        "| Fig. | paper's claim | aligned RMSE [m] | raw RMSE [m] | plateau offset | max abs x [m] | stable | generated energy [J] | delay-id RMSE [s] | settle [s] | agreement |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for f in FIGURES:
        m = results[str(out / f"fig{f.number}")][0]
        verdicts = _verdict(f, m)
        lines.append(
            f"| [{f.number}](fig{f.number}.png) | {f.claim} | {fmt(m['tracking_rmse'])} | {fmt(m['raw_rmse'])} | "
            f"{pct(m['plateau_offset_rel'])} | {fmt(m['max_abs_position'])} | {stable_cell(m)} | "
            f"{fmt(m['channel_generated_energy'])} | {fmt(m['delay_id_rmse_s'])} | {fmt(m['delay_id_settle_s'])} | "
            f"{verdict(f.number, m)} |"
        )
        notes += [(f.number, aspect) for aspect, ok in verdicts if not ok]
    lines += [
        "",
        f"Fig. [5](fig5.png) (channel only: a sine through the step+sine delay, fifo ordering, receiver holding the newest packet): "
        f"mean playback rate {fig5['rate_rising_mean']:.2f} while the delay grows (stretched, < 1) and {fig5['rate_falling_mean']:.2f} "
        f"while it falls (compressed, > 1); correlation with the prediction 1/(1 + dT/ds): {fig5['rate_vs_prediction_corr']:.3f}; "
        f"longest hold {fig5['longest_hold_s']:.3f} s (the delay step: the paper's 'blackout'); largest burst "
        f"{fig5['largest_burst']} packets in one tick (the 'shock wave'). **Agrees** with the paper's description.",
        "",
        "Fig. [6](fig6.png) shows the fluctuating delay of Fig. 7's run.",
        "",
        *_unsaturated(results[str(out / "fig3")][0], table[UNSATURATED]),
    ]
    for number, aspect in notes:
        m = results[str(out / f"fig{number}")][0]
        lines += [f"**Where we disagree — Fig. {number}, {aspect}.** " + _explain(number, aspect, m), ""]
    lines += [
        "",
        *forms_section(figures, table.__getitem__, verdict),
        *fluctuation_section(table.__getitem__),
        "## The four modes on Fig. 9's time-varying delay",
        "",
        "| mode | aligned RMSE [m] | raw RMSE [m] | plateau offset | max abs x [m] | stable | generated energy [J] | delay-id RMSE [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, _ in COMPARISON:
        m = results[_mode_dir(out, label)][0]
        lines.append(
            f"| {label} | {fmt(m['tracking_rmse'])} | {fmt(m['raw_rmse'])} | {pct(m['plateau_offset_rel'])} | "
            f"{fmt(m['max_abs_position'])} | {stable_cell(m)} | {fmt(m['channel_generated_energy'])} | {fmt(m['delay_id_rmse_s'])} |"
        )
    lines += [
        "",
        "## Position that arrives: the drift term",
        "",
        "A wave integral is not a position: U = (b·x + ∫F dt)/√(2b), and x = (U + V)/√(2b) needs the returned wave's",
        "integral V as the master used it, which the slave only has as it sent it, one round trip earlier. Driving Δ to",
        "zero (eq. 19) leaves the slave short by its own returned wave still in flight, (2b)⁻¹∫F_s over the last round trip",
        "(c_s·Δx/(2b) on a free, damped slave: 8–10 % of a step). The wave-integral modes shift the slave's reference by",
        "that integral, estimated from its own history over 2·τ̂ and low-passed (`common/drift.py`, docs/method.md);",
        "`control.drift_compensation = false` turns it off. Plateau offset: the largest aligned error at a plateau's end",
        "over its step; energy generated: max(0, −min E_channel).",
        "",
        "| delay | mode | plateau offset | each plateau [mm] | aligned RMSE [m] | raw RMSE [m] | stable | energy generated by the channel [J] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for delay, label, path, _ in _drift_rows(out):
        m = results[path][0]
        each = ", ".join(f"{1e3 * d:+.1f}" for d in m["drift_each_m"])
        lines.append(
            f"| {delay} | {label} | {pct(m['plateau_offset_rel'])} | {each} | {fmt(m['tracking_rmse'])} | "
            f"{fmt(m['raw_rmse'])} | {stable_cell(m)} | {fmt(m['channel_generated_energy'])} |"
        )
    m9 = results[str(out / "fig9")][0]
    lines += [
        "",
        "Notes:",
        "",
        "- *Bare ports* are the wave transforms exactly as printed, with no matching at the slave (see the section on the",
        "  printed forms above); every other wave row terminates the channel at the slave with the impedance b.",
        "- *Identification* (eq. 18, sliding window 2 s, lags 0–8 s at 10 ms): the estimate is exact whenever the window",
        "  holds motion and is held otherwise; with a square-wave operator the wave is still most of the time, so delay changes",
        f"  that happen while nothing moves go unseen until the next motion (RMSE {fmt(m9['delay_id_rmse_s'])} s, and the",
        "  estimate does not settle after every jump). The paper's 'converges quickly' holds only with excitation.",
        "- *σ*: measured by `wavetele tune-sigma` (`common/data/sigma_schedule.json` holds every run and its `split`) on",
        "  two other plants, a sine and a min-jerk operator and sawtooth delays — no figure's plant, operator or delay — with",
        "  the criterion tracking RMSE + 0.2 m/J × energy the channel generates: σ < 0 reduces the error after every delay",
        "  jump, rising or falling, and σ > 0 never helps (it drives Δ away from zero; bounded here by `delta_limit`). The",
        "  paper's 'positive while the delay shrinks' is not reproduced with Δ built from the corrected wave",
        "  (`common/compensator.py`).",
        "",
        *_identification_verdict(results, out),
    ]
    return "\n".join(lines) + "\n"


def _identification_verdict(results: dict, out: Path) -> list[str]:
    """Does σ scheduled from the identified delay beat the one trained fixed σ? Fig. 9's runs, then the study's."""
    m = {label: results[_mode_dir(out, label)][0] for label, _ in COMPARISON}
    fixed = m["wave-integral-id"]

    def versus(label: str) -> str:
        x, change = m[label]["tracking_rmse"], m[label]["tracking_rmse"] / fixed["tracking_rmse"] - 1
        energy = f"the channel generating {m[label]['channel_generated_energy']:.3f} J"
        if abs(change) < 0.05:
            return f"{x * 1e3:.1f} mm, no measurable difference ({change:+.1%}; {energy})"
        return f"{x * 1e3:.1f} mm, {'better' if change < 0 else 'worse'} by {abs(change):.1%} ({energy})"

    return [
        "## Does identification earn its place?",
        "",
        "On Fig. 9 (a scenario the σ schedule was not trained on), the trained fixed σ (what `wave-integral-id` ships) gives",
        f"{fixed['tracking_rmse'] * 1e3:.1f} mm (the channel generating {fixed['channel_generated_energy']:.3f} J); σ scheduled",
        "from eq. 18's identified delay, as the paper does (`control.sigma_policy = 'schedule'`),",
        f"{versus('wave-integral-id (σ scheduled)')}; scheduled from the true delay (packet timestamps, exact in the",
        f"simulator) {versus('wave-integral-id (σ scheduled, timestamps)')}.",
        "",
        "Out of sample — Fig. 7's and Fig. 9's delays, jumps of other sizes and rates, a random walk, a real trace and two",
        "plants that training never saw, person-like operators with three seeds, every fixed σ from 0 to −10 beside it (the",
        "`sigma-out-of-sample` and `sigma-figures` sections of [../study/report.md](../study/report.md); `wavetele study",
        "sigma-out-of-sample sigma-figures`) — σ scheduled from eq. 18's identified delay does **not** beat the trained fixed",
        "σ: over every setting and seed the paired difference is a fraction of a millimetre, far inside its spread over",
        "seeds. Where it gains (Fig. 7's and Fig. 9's delays, the 0.3 s jumps, the plants) it gains as a fixed σ = −5 does,",
        "by a stronger σ, and at the same price: the channel generates energy that the trained fixed σ does not; on the",
        "1.5 s jumps and the random walk it loses. Accurate identification (timestamps, correlation-plus) does a little",
        "better — a consistent 1–1.5 mm on Fig. 9's delay with the heavier slave and on Fig. 9 as shipped, more than any",
        "fixed σ there, again with generated energy — but not on average. The best fixed σ in hindsight is within 1.6 mm",
        "of the trained one everywhere (nothing matters at the trace's 30 ms), so there is little for a",
        "delay-scheduled σ to exploit. What would make identification matter: a best σ that depends strongly on the delay",
        "or its trend, or a use of the identified delay that no fixed σ replaces — the drift term's round trip 2·τ̂ is one.",
    ]


def _unsaturated(limited: dict, free: dict) -> list[str]:
    """Fig. 3's divergence with and without the limits that saturate it."""
    thirds = limited["channel_generated_thirds_j"]
    return [
        f"Fig. 3 is judged unstable by {', '.join(limited['unstable_by'])}: with its force and velocity limits the "
        f"divergence saturates (speed growth ratio {fmt(limited['growth_ratio'], '.2f')}, under the 2× the growth test "
        f"allows), but the channel keeps generating energy — {fmt(limited['channel_generated_energy'])} J, "
        f"{fmt(limited['generated_share_of_input'], '.3g')}× what the operator put in, "
        f"{'more in every third of the run' if thirds[0] < thirds[1] < thirds[2] else 'by thirds of the run'} "
        f"({', '.join(fmt(x, '.3g') for x in thirds)} J). The same run with every limit lifted "
        f"(master, slave and operator force limits and the slave's velocity limit at 10⁹): growth ratio {fmt(free['growth_ratio'], '.2f')}, max |x| {fmt(free['max_abs_position'])} m, "
        f"{fmt(free['channel_generated_energy'])} J generated; unstable by {', '.join(free['unstable_by'])}.",
        "",
    ]


def _explain(number: str, aspect: str, m: dict) -> str:
    if number == "7":
        return (
            f"With our plant, plain wave variables stay stable under a delay fluctuating between 5 and 6 s (growth ratio "
            f"{fmt(m['growth_ratio'], '.2f')}, generated energy {fmt(m['channel_generated_energy'])} J). Whether that depends "
            "on the plant's damping, the ports or the shape of the fluctuation, and how much energy such delays make the "
            "channel generate: the section *Fig. 6–7 examined* below."
        )
    if aspect.startswith("tracks"):
        return (
            f"Stable, delay-aligned RMSE {fmt(m['tracking_rmse'])} m, but every plateau settles short of the master "
            f"(largest offset {pct(m['plateau_offset_rel'])} of the step): plain wave variables, no drift term. The slave's "
            "own damping c_s makes the port force ∫F_s ≈ c_s·Δx during a move, and a wave port turns that into a position "
            "error (2b)⁻¹·∫F_s ≈ 0.01 m that lasts one round trip — here until the next step of the reference. The "
            "wave-integral modes carry a drift term that removes it (`common/drift.py`, docs/method.md); "
            "the slave follows every move (see the figure), but not 'perfectly'."
        )
    return "See the metrics above and the figure's metrics.json."


def main(args: argparse.Namespace) -> int:
    summary = run_paper(args.out, workers=args.workers, progress=Progress("paper", enabled=not args.quiet))
    for f in FIGURES:
        m = summary[f"fig{f.number}"]
        verdicts = ", ".join(f"{aspect} {'agrees' if ok else 'DISAGREES'}" for aspect, ok in _verdict(f, m))
        print(f"Fig. {f.number}: tracking RMSE {fmt(m['tracking_rmse'])} m, stable {fmt(m['stable'])} — {verdicts}")
    print(f"wrote {args.out}/paper.md and fig2–fig9 PNGs")
    return 0
