"""Figures only a recording can give: loop-timing histograms, and identified against true delay."""

from __future__ import annotations

import numpy as np

from wavetele.analysis.plots import plt

__all__ = ["delay_figure", "loop_timing_figure"]


def loop_timing_figure(columns: dict[str, dict[str, np.ndarray]], title: str) -> plt.Figure:
    """One histogram (log counts) per role and loop statistic in µs: ``columns[role][name] = values``."""
    roles = [r for r in columns if columns[r]]
    width = max((len(c) for c in columns.values()), default=1)
    fig, axes = plt.subplots(max(1, len(roles)), width, figsize=(4 * width, 3 * max(1, len(roles))), squeeze=False)
    for row, role in enumerate(roles):
        for col, (name, values) in enumerate(columns[role].items()):
            ax = axes[row][col]
            v = values[np.isfinite(values)]
            if v.size:
                ax.hist(v, bins=80, color="C0" if role == "master" else "C1")
                p50, p99 = np.percentile(v, [50, 99])
                for q, ls in ((p50, "-"), (p99, "--")):
                    ax.axvline(q, color="k", lw=0.8, ls=ls)
                ax.set_title(f"{role} {name}: p50 {p50:.0f}, p99 {p99:.0f}, max {v.max():.0f}", fontsize=8)
            ax.set_yscale("log")
            ax.set_xlabel("µs")
        for col in range(len(columns[role]), width):
            axes[row][col].set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def delay_figure(
    series: dict[str, np.ndarray],
    reidentified: dict[str, np.ndarray],
    packets: dict[str, tuple[np.ndarray, np.ndarray]],
    title: str,
) -> plt.Figure:
    """Per direction: each packet's applied delay, the held packet's true delay, and the identified delays."""
    t = series["master.t"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for ax, direction, true_key, receiver in (
        (axes[0], "m2s", "net.fwd_delay", "slave"),
        (axes[1], "s2m", "net.bwd_delay", "master"),
    ):
        if direction in packets:
            pt, pd = packets[direction]
            ax.plot(pt, pd, ".", ms=1, color="0.75", label="each packet (netem applied)")
        ax.plot(t, series[true_key], color="k", lw=1.2, label="true, held packet")
        locked = series.get(f"{receiver}.tau_locked")
        if locked is not None and np.any(locked > 0):
            ax.plot(
                t, np.where(locked > 0, series[f"{receiver}.tau_hat"], np.nan), color="C3", lw=1, label=f"{receiver} online τ̂"
            )
        if direction == "m2s":
            for i, (name, tau) in enumerate(reidentified.items()):
                ax.plot(t, tau, lw=0.8, ls="--", color=f"C{i}", label=f"offline {name}")
        ax.set_ylabel(f"{'forward' if direction == 'm2s' else 'backward'} delay [s]")
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig
