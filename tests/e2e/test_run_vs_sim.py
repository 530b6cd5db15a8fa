"""The main job end to end: real processes agree with the lockstep simulator on the same scenario."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from e2e.procs import WAVETELE, run_command
from e2e.recorded import send_ns_by_seq
from unit.drift_replay import replayed_forces
from wavetele.common.metrics import compute_metrics
from wavetele.common.metrics_extended import extended_metrics
from wavetele.common.scenario import Scenario, apply_overrides, load_scenario

from wavetele.recording.reader import Recording
from wavetele.recording.series import truth_table
from wavetele.sim.lockstep import simulate

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]


# short-delay with a fixed σ (mode wave-integral): the comparison is of the processes and the transport
# against the simulator. With σ scheduled from the identified delay the method amplifies millisecond
# timing: with the correlation estimator real runs scattered 22–31 mm around the simulator's 26.5 mm,
# with the timestamp estimator (which follows Zenoh's transit spikes) 25.5–30.9 mm around 23.9 mm.
SCENARIO = ["short-delay", "--mode", "wave-integral"]


def _run_and_sim(tmp_path, argv: list[str], timeout: float) -> tuple[dict, dict, Scenario, Path]:
    """A real ``wavetele run`` of ``argv`` and the simulator on the scenario it wrote, with the delays its packets took:
    (run's metrics, sim's, scenario, folder)."""
    out = tmp_path / "run"
    r = run_command([*WAVETELE, "run", *argv, "--out", str(out), "--quiet"], timeout=timeout)
    assert r.returncode == 0, r.stdout + r.stderr
    real = json.loads((out / "metrics.json").read_text())
    sc = load_scenario(out / "scenario.toml")
    series = simulate(_as_delivered(sc, Recording(out / "run.mcap"), tmp_path)).series
    sim = compute_metrics(
        series, mode=sc.control.mode, max_position_m=sc.stability.max_position_m, growth_ratio=sc.stability.growth_ratio
    )
    sim.update(extended_metrics(series, sc))
    return real, sim, sc, out


def _as_delivered(sc: Scenario, rec: Recording, folder: Path) -> Scenario:
    """``sc`` with each direction's delay the one its packets took, from the send stamp to netem's release, as a trace by
    send tick. On a loaded host netem releases milliseconds late now and then (CI: a bare loop beside the run 20 ms late
    at p99), which the scenario's own profile cannot know; with the run's delays the comparison is of the stations, not
    of the host. Packets still in flight at the end get a delay past the run's end."""
    truth, rate, overrides = truth_table(rec), sc.run.rate_hz, []
    for key, direction in (("m2s", "forward"), ("s2m", "backward")):
        sent = send_ns_by_seq(rec, f"{key}/sent")
        tr = truth[key]
        first = (tr["fate"] == "delivered") & (tr["copy"] == 0)
        took = {
            q: (rel - sent[q]) / 1e9
            for q, rel in zip(tr["seq"][first].tolist(), tr["release_ns"][first].tolist(), strict=True)
            if q in sent
        }
        lines = [f"{q / rate!r},{took[q]!r}" for q in sorted(took)]
        lines.append(f"{(max(took) + 1) / rate!r},{sc.run.duration_s!r}")
        path = folder / f"{key}-delays.csv"
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        overrides.append(f'network.{direction}.delay={{kind = "trace", path = "{path}"}}')
    return apply_overrides(sc, overrides)


def _complete(out: Path, real: dict, sc: Scenario, in_flight_s: float = 0.0) -> Recording:
    """The file alone holds every stream of the run, and the stations' loops kept their rate; packets sent in the
    last ``in_flight_s`` may still be on their way at the end, the others were received."""
    assert real["recording_complete"] is True
    rec = Recording(out / "run.mcap")
    counts = {c.key: c.count for c in rec.channels.values()}
    n = sc.n_ticks
    for key in ("m2s/sent", "s2m/sent", "state/master", "state/slave"):
        assert counts[key] == n, (key, counts[key], n)
    assert counts["m2s/recv"] > 0.9 * (n - in_flight_s * sc.run.rate_hz) and counts["netem/truth"] >= 2 * counts["m2s/recv"] * 0.9
    for role in ("master", "slave"):
        loop = real[role]["loop"]
        assert loop["ticks"] == n and loop["skipped_ticks"] == 0
    return rec


def test_run_agrees_with_sim_and_leaves_a_complete_recording(tmp_path):
    real, sim, sc, out = _run_and_sim(tmp_path, SCENARIO, timeout=200)
    assert real["stable"] == sim["stable"]
    assert real["tracking_rmse"] == pytest.approx(sim["tracking_rmse"], rel=0.15), (real["tracking_rmse"], sim["tracking_rmse"])
    rec = _complete(out, real, sc)
    # the live slave applied the drift term through common's piece: its actuator force, tick by tick, is the PD law on
    # the commanded position shifted by DriftCompensator fed the recorded history (without the term it is not)
    fields = ("w_in", "w_out", "x_d", "x", "v", "tau_hat", "tau_locked", "flags", "f_actuator")
    order = np.argsort(rec.array("state/slave", "tick"), kind="stable")
    slave = {k: rec.array("state/slave", k)[order] for k in fields}
    with_term, without = replayed_forces(sc, slave)
    stepped = np.isfinite(with_term)
    assert np.mean(stepped) > 0.9
    np.testing.assert_allclose(slave["f_actuator"][1:][stepped], with_term[stepped], rtol=0, atol=1e-9)
    assert np.max(np.abs(slave["f_actuator"][1:] - without)[stepped]) > 0.05


# arm7-contact, the MuJoCo arm pressing on its surface, with a fixed σ as above, for 9 s: the first press leaves the
# master at about 1.5 s and reaches the slave 4–5 s later, so the last 2–3 s are in contact. The test took 51.7–59.2 s
# at load 8–10 on 2 cores shared with other work, 26.8 s at load 4 (2026-12-21), most of it the analysis after the run.
ARM_SCENARIO = ["arm7-contact", "--mode", "wave-integral", "--duration", "9"]


@pytest.mark.timeout(120)
def test_the_mujoco_arm_run_agrees_with_sim_and_records_its_contact_forces(tmp_path):
    real, sim, sc, out = _run_and_sim(tmp_path, ARM_SCENARIO, timeout=110)
    assert real["stable"] == sim["stable"] is True
    assert real["tracking_rmse"] == pytest.approx(sim["tracking_rmse"], rel=0.15), (real["tracking_rmse"], sim["tracking_rmse"])
    assert sim["contact_fraction"] > 0.1 and real["contact_fraction"] == pytest.approx(sim["contact_fraction"], abs=0.05)
    assert real["contact_force_mean_n"] == pytest.approx(sim["contact_force_mean_n"], rel=0.25)
    for i in (1, 3):  # the pressing joints, shoulder and elbow
        assert real["tracking_rmse_each"][i] == pytest.approx(sim["tracking_rmse_each"][i], rel=0.2)
    rec = _complete(out, real, sc, in_flight_s=5.0)  # the delay is 4–5 s in the first 20 s of the scenario
    # MuJoCo's contact force is in the recording, as the slave computed it
    f_z = rec.array("state/slave", "f_contact_z")
    assert len(f_z) == sc.n_ticks and np.all(np.isfinite(f_z))
    assert np.mean(f_z > 0) == pytest.approx(real["contact_fraction"], abs=1e-3)
