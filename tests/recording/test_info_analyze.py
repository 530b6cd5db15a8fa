"""``wavetele info`` (counts, rates, sequence gaps) and ``wavetele analyze`` (the sim metrics and more) on recordings."""

from __future__ import annotations

import json
import subprocess

import pytest
from recording.conftest import SAMPLE, WAVETELE
from wavetele.common.packets import WavePacket, encode
from wavetele.common.station import MASTER_FIELDS, SLAVE_FIELDS

from wavetele.analysis.analyze import analyze
from wavetele.analysis.info import describe, seq_stats
from wavetele.analysis.runfiles import write_outputs
from wavetele.bench.synth import synthetic_scenario
from wavetele.recording.layout import McapSink, stamp
from wavetele.recording.reader import Recording
from wavetele.sim.lockstep import simulate


def test_seq_stats_counts_gaps_duplicates_and_reordering():
    seqs = [0, 1, 2, 3, 6, 5, 7, 7, 8, 12]
    s = seq_stats([(1, q) for q in seqs] + [(2, 0), (2, 1)])
    assert (s.incarnations, s.missing, s.duplicates, s.reordered, s.longest_gap) == (2, 4, 1, 1, 3)


def test_describe_reports_counts_rates_and_gaps(tmp_path):
    path = tmp_path / "gaps.mcap"
    sink = McapSink.create(path)
    for seq in (s for s in range(1000) if s not in (100, 101, 500)):
        data = encode(WavePacket("g", 0, 1, seq, seq, seq * 1_000_000, 0.0, 0.0))
        sink.write("wavetele/g/m2s/recv", 10**9 + seq * 1_000_000, data, *stamp("wave", data, 0))
    sink.finish()
    d = describe(path)
    (ch,) = d["channels"]
    assert ch["count"] == 997 and ch["rate_hz"] == pytest.approx(1000, rel=0.01)
    assert ch["seq"]["missing"] == 3 and ch["seq"]["longest_gap"] == 2
    assert d["duration_s"] == pytest.approx(0.999)


def test_the_sample_holds_every_current_station_field():
    """A change of the station fields makes the sample stale: regenerate it with tests/recording/make_sample.py."""
    rec = Recording(SAMPLE)
    for role, fields in (("master", MASTER_FIELDS), ("slave", SLAVE_FIELDS)):
        have = set(next(rec.messages(f"state/{role}")).value)
        missing = set(fields) - have
        assert not missing, f"{SAMPLE} lacks {role} fields {sorted(missing)}: run .venv/bin/python tests/recording/make_sample.py"


def test_info_cli_on_the_sample(tmp_path):
    res = subprocess.run([*WAVETELE, "info", str(SAMPLE)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    for text in ("m2s/sent", "state/slave", "netem/truth", "seq:", "scenario.toml", "meta/netem"):
        assert text in res.stdout
    res = subprocess.run([*WAVETELE, "info", "--json", str(SAMPLE)], capture_output=True, text=True, timeout=60)
    assert json.loads(res.stdout)["messages"] > 1000


@pytest.mark.timeout(120)
def test_analysis_of_a_synthetic_recording_gives_the_sim_metric_keys(synth_file, tmp_path):
    sc = synthetic_scenario(2.0)
    metrics = analyze(synth_file, tmp_path / "an")
    sim_keys = set(write_outputs(tmp_path / "sim", sc, simulate(sc).series))
    assert sim_keys <= set(metrics)
    for name in ("metrics.json", "series.npz", "overview.png", "loop_timing.png", "delay.png"):
        assert (tmp_path / "an" / name).stat().st_size > 0
    on_disk = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert on_disk["stable"] is True
    fwd = on_disk["packets"]["forward"]
    assert fwd["truth"]["fates"]["loss"] > 0 and 0.0 < fwd["truth"]["loss_rate"] < 0.05
    assert fwd["truth"]["applied_delay_s"]["p50"] == pytest.approx(0.05, abs=0.005)
    assert fwd["observed"]["sent"] == 2000 and fwd["observed"]["duplicates"] == 0
    assert set(on_disk["loop"]["slave"]) == {"late_us", "body_us", "tick_interval_us"}
    reid = on_disk["reidentification"]
    assert set(reid) == {"correlation", "gcc-phat", "timestamp", "online"}
    # the offline correlator sees the stream the slave saw: it lands where the slave's own estimate does
    assert reid["correlation"]["rmse_s"] == pytest.approx(reid["online"]["rmse_s"], rel=0.25)
    assert reid["timestamp"]["rmse_s"] < 0.005


@pytest.mark.timeout(120)
def test_analyze_cli_on_the_sample(tmp_path):
    res = subprocess.run(
        [*WAVETELE, "analyze", str(SAMPLE), "--out", str(tmp_path / "a"), "--quiet"], capture_output=True, text=True, timeout=110
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert metrics["source"]["scenario_from"] == "recorded"
    assert metrics["source"]["scenario"] == Recording(SAMPLE).scenario().run.name
    assert metrics["packets"]["forward"]["truth"]["packets"] > 0
    assert metrics["reidentification"]["timestamp"]["rmse_s"] is not None
