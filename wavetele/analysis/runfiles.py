"""What every run leaves in its output folder: series, metrics.json and the overview plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wavetele.common.metrics import METRIC_KEYS, compute_metrics
from wavetele.common.metrics_extended import extended_metrics
from wavetele.common.scenario import Scenario
from wavetele.kit.strict_json import dumps, json_safe

__all__ = ["headline_json", "load_npz", "run_metrics", "save_series", "write_outputs"]


def headline_json(metrics: dict) -> str:
    """The one-line summary ``sim`` and ``run`` print: the headline metrics as JSON."""
    return json.dumps({k: json_safe(metrics.get(k)) for k in METRIC_KEYS})


def save_series(path: Path, series: dict, meta: dict) -> Path:
    """The per-tick series as a compressed ``.npz`` (one array per key, ``meta`` as JSON)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, __meta__=np.array(json.dumps(json_safe(meta))), **series)
    return path


def load_npz(path: Path) -> tuple[dict, dict]:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["__meta__"])) if "__meta__" in z.files else {}
        return {k: z[k] for k in z.files if k != "__meta__"}, meta


def run_metrics(sc: Scenario, series: dict) -> dict:
    """Every metric of one run (``compute_metrics`` with the scenario's stability criterion, and the extended ones)."""
    st = sc.stability
    metrics = compute_metrics(
        series,
        mode=sc.control.mode,
        max_position_m=st.max_position_m,
        growth_ratio=st.growth_ratio,
        generated_share=st.generated_share,
    )
    metrics.update(extended_metrics(series, sc))
    return metrics


def write_outputs(out: Path, sc: Scenario, series: dict, extra: dict | None = None, *, title: str | None = None) -> dict:
    """Compute metrics, write ``metrics.json``, ``series.npz``, ``overview.png`` (and ``joints.png`` for
    n DOF); return the metrics."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = run_metrics(sc, series)
    metrics.update(extra or {})
    (out / "metrics.json").write_text(dumps(metrics), encoding="utf-8")
    save_series(out / "series.npz", series, {"scenario": sc.to_dict(), "metrics": metrics})
    from wavetele.analysis import plots  # matplotlib only here: a study worker, which needs json_safe, loads it 0.6 s faster

    title = title or f"{sc.run.name} — {sc.control.mode}"
    plots.save(plots.overview(series, title), out / "overview.png")
    if sc.run.dof > 1:
        plots.save(plots.joints(series, title), out / "joints.png")
    return metrics
