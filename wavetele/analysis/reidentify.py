"""Offline re-identification of the forward delay with every estimator, from a recording alone.

The slave's receive port is rebuilt tick by tick: the sent stream ``x1`` from the recorded
``m2s/recv`` packets (``m2s/sent`` without netem), each admitted at the slave tick after the
recorder received it (recorder clock moved to the slave's by the median of
``log_time − t_ns`` of the slave's telemetry); the held stream ``x2`` is what the slave
really held (the packet its ``rx_seq`` names). Each estimator of
``common.identification`` gets the same feed, with the scenario's identification settings,
so their errors against netem's truth can be compared side by side.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from wavetele.analysis.analyze_args import ESTIMATORS
from wavetele.common.identification import IdentificationConfig, make_estimator
from wavetele.common.metrics import SETTLE_TOLERANCE_S
from wavetele.common.packets import M2S, SequenceGate, decode
from wavetele.common.receiver import ReceivePort
from wavetele.common.scenario import Scenario
from wavetele.recording.reader import Recording
from wavetele.recording.series import clock_shift_ns, station_table

__all__ = ["ESTIMATORS", "compare", "reidentify"]


def _packets(rec: Recording, sc: Scenario) -> tuple[list, np.ndarray]:
    keys = {c.key for c in rec.channels.values()}
    key = "m2s/recv" if "m2s/recv" in keys else "m2s/sent"
    packets, times = [], []
    for m in rec.raw(key):
        res = decode(m.data, session=rec.session, direction=M2S, dof=sc.run.dof)
        if res.packet is not None:
            packets.append(res.packet)
            times.append(m.log_ns)
    return packets, np.array(times, dtype=np.int64)


def reidentify(
    rec: Recording, sc: Scenario, estimators: tuple[str, ...] = ESTIMATORS, progress: Callable[[float], None] | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """Per estimator: ``t_ns`` (slave clock), ``tau_s`` and ``locked`` at every slave tick."""
    slave = station_table(rec, "slave")
    ticks, t_ns = slave["tick"], slave["t_ns"]
    rx_seq = slave.get("rx_seq", np.full(len(ticks), -1))
    stamps = [m.publish_ns - m.log_ns for m in rec.raw("state/slave")]
    to_slave = int(np.median(stamps)) if stamps else 0  # recorder clock → slave clock (plus one hop)
    packets, arrival = _packets(rec, sc)
    arrival = arrival + to_slave
    by_seq = {p.seq: p.w for p in packets}
    clock_offset = clock_shift_ns(slave)
    meta = rec.metadata.get("meta/slave", {})
    dt_ns = round(sc.dt * 1e9)
    t0 = int(meta["start_ns"]) if meta.get("start_ns", "").isdigit() else int(t_ns[0] - ticks[0] * dt_ns)
    out: dict[str, dict[str, np.ndarray]] = {}
    for n_est, name in enumerate(estimators):
        cfg: IdentificationConfig = replace(sc.identification, estimator=name)
        port = ReceivePort(sc.run.dof, sc.dt, make_estimator(cfg, sc.dt, sc.run.dof), SequenceGate(), t0_ns=t0)
        port.set_clock_offset(clock_offset)
        tau = np.zeros(len(ticks))
        locked = np.zeros(len(ticks), dtype=bool)
        k = 0
        for i, (j, t) in enumerate(zip(ticks.tolist(), t_ns.tolist(), strict=True)):
            while k < len(packets) and arrival[k] <= t:
                port.receive(packets[k], int(arrival[k]))
                k += 1
            held = by_seq.get(int(rx_seq[i]))
            if held is not None:
                port.w = held
            port.end_tick(j)
            est = port.estimator.estimate()
            tau[i], locked[i] = est.tau_s, est.locked
            if progress is not None and not i % 2000:
                progress((n_est + i / len(ticks)) / len(estimators))
        out[name] = {"t_ns": t_ns, "tau_s": tau, "locked": locked}
    return out


def _score(t: np.ndarray, tau: np.ndarray, true: np.ndarray, use: np.ndarray) -> dict:
    if not np.any(use):
        return {"rmse_s": None, "bias_s": None, "locked_at_s": None, "outlier_rate": None}
    a = int(np.argmax(use))
    err = tau[a:] - true[a:]
    return {
        "rmse_s": float(np.sqrt(np.mean(err**2))),
        "bias_s": float(np.mean(err)),
        "locked_at_s": float(t[a]),
        "outlier_rate": float(np.mean(np.abs(err) > 5 * SETTLE_TOLERANCE_S)),
    }


def compare(
    estimates: dict[str, dict[str, np.ndarray]], series: dict[str, np.ndarray], t0_ns: int, slave_shift_ns: int = 0
) -> tuple[dict[str, dict], dict[str, np.ndarray]]:
    """RMSE, bias and lock time of each estimate, and of the slave's own (``online``), against the true forward delay.

    Errors count from the first lock once the slave holds a packet, as ``delay_id_rmse_s`` does.
    Also returns each estimate resampled onto ``master.t`` (NaN before it locks).
    """
    t, true = series["master.t"], series["net.fwd_delay"]
    arrived = np.asarray(series["slave.rx_seq"]) >= 0
    summary: dict[str, dict] = {}
    resampled: dict[str, np.ndarray] = {}
    for name, e in estimates.items():
        ts_ns = e["t_ns"] + slave_shift_ns - t0_ns
        idx = np.clip(np.searchsorted(ts_ns, np.round(t * 1e9), side="right") - 1, 0, len(ts_ns) - 1)
        tau, locked = e["tau_s"][idx], e["locked"][idx]
        resampled[name] = np.where(locked, tau, np.nan)
        summary[name] = _score(t, tau, true, locked & arrived)
    summary["online"] = _score(
        t, np.asarray(series["slave.tau_hat"]), true, (np.asarray(series["slave.tau_locked"]) > 0) & arrived
    )
    return summary, resampled
