"""The Python API: typed messages with key and time filters, arrays, and the series against the simulator's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from wavetele.common.metrics import compute_metrics
from wavetele.common.packets import WavePacket

from wavetele.bench.synth import synthetic_scenario
from wavetele.recording.reader import Recording, select_topics
from wavetele.sim.lockstep import simulate


def test_channels_session_metadata_and_scenario(synth_file):
    rec = Recording(synth_file)
    assert rec.session == "synth"
    assert {"m2s/sent", "m2s/recv", "s2m/sent", "s2m/recv", "state/master", "state/slave", "netem/truth"} <= {
        c.key for c in rec.channels.values()
    }
    assert rec.channels["wavetele/synth/state/master"].count == 2000
    assert {"meta/master", "meta/slave", "meta/netem"} <= set(rec.metadata)
    assert rec.metadata["meta/netem"]["seed"] == "7"
    assert rec.scenario() == synthetic_scenario(2.0)
    assert rec.duration_s == pytest.approx(2.0, abs=0.01)


def test_messages_are_typed_and_filtered_by_key_and_time(synth_file):
    rec = Recording(synth_file)
    waves = list(rec.messages("m2s/sent", start=0.5, end=0.6))
    assert len(waves) == pytest.approx(100, abs=2)
    assert all(isinstance(m.value, WavePacket) and m.kind == "wave" for m in waves)
    assert all(rec.start_ns + 0.5e9 <= m.log_ns < rec.start_ns + 0.6e9 for m in waves)
    assert [m.value.seq for m in waves] == list(range(waves[0].value.seq, waves[0].value.seq + len(waves)))
    assert waves[0].publish_ns == waves[0].value.send_ns and waves[0].sequence == waves[0].value.seq
    states = list(rec.messages(["state/*"], end=0.01))
    assert {m.key for m in states} == {"state/master", "state/slave"}
    assert isinstance(states[0].value, dict) and "x" in states[0].value
    truth = next(rec.messages("wavetele/synth/netem/truth"))
    assert truth.value["fate"] in ("delivered", "loss")
    log_times = [m.log_ns for m in rec.messages(exclude=["state/*", "netem/*"], end=0.2)]
    assert log_times == sorted(log_times)


def test_array_loads_a_field_in_one_call(synth_file):
    rec = Recording(synth_file)
    x = rec.array("state/slave", "x")
    assert x.shape == (2000,) and x.dtype == float and np.ptp(x) > 0.01
    assert rec.array("state/slave", "tick").tolist() == list(range(2000))
    w = rec.array("m2s/sent", "w")
    assert w.shape == (2000, 1)
    assert np.array_equal(rec.array("m2s/sent", "send_ns"), rec.array("m2s/sent", "t"))
    assert np.array_equal(rec.array("m2s/sent", "publish_ns"), rec.array("m2s/sent", "t"))


def test_array_and_topic_errors_name_what_exists(synth_file):
    rec = Recording(synth_file)
    with pytest.raises(ValueError, match="no field 'nope'"):
        rec.array("state/slave", "nope")
    with pytest.raises(ValueError, match="matches no channel"):
        rec.array("state/robot", "x")
    with pytest.raises(ValueError, match="matches 2 channels"):
        rec.topic("state/*")


def test_select_topics_globs_whole_topics_or_suffixes():
    topics = ["wavetele/a/m2s/sent", "wavetele/a/m2s/recv", "wavetele/a/state/slave"]
    assert select_topics(topics, "m2s/*") == topics[:2]
    assert select_topics(topics, None, ["*/recv"]) == [topics[0], topics[2]]
    assert select_topics(topics, "wavetele/a/**/slave") == [topics[2]]


def test_series_has_the_simulator_keys_and_close_metrics(synth_file):
    sc = synthetic_scenario(2.0)
    recorded = Recording(synth_file).series()
    simulated = simulate(sc).series
    assert set(simulated) <= set(recorded)
    n = len(recorded["master.t"])
    assert all(len(v) == n for v in recorded.values())
    assert np.all(np.diff(recorded["master.t"]) > 0) and recorded["master.t"][0] == 0.0
    m_rec = compute_metrics(recorded, mode=sc.control.mode, max_position_m=1.0, growth_ratio=2.0)
    m_sim = compute_metrics(simulated, mode=sc.control.mode, max_position_m=1.0, growth_ratio=2.0)
    assert m_rec["stable"] and m_sim["stable"]
    # the same stations and link model, only real-time arrival times: the runs agree closely
    assert m_rec["tracking_rmse"] == pytest.approx(m_sim["tracking_rmse"], rel=0.1)
    assert m_rec["max_abs_position"] == pytest.approx(m_sim["max_abs_position"], rel=0.02)
    delivered = recorded["net.fwd_delay"][recorded["slave.rx_seq"] >= 0]
    assert delivered.min() > 0.045 and delivered.max() < 0.16  # step 0.05 → 0.15 s with ±2 ms jitter


def test_the_readme_example_runs(monkeypatch):
    """The Python API example of the README section, run as printed (on recordings/sample.mcap)."""
    root = Path(__file__).resolve().parents[2]
    text = (root / "docs" / "recording.md").read_text(encoding="utf-8")
    example = text.split("### Python API", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(root)
    scope: dict = {}
    exec(compile(example, "docs/recording.md", "exec"), scope)
    assert scope["scenario"].run.name == "sample"
    assert len(scope["x_s"]) == len(scope["t_send"]) and "net.fwd_delay" in scope["series"]
