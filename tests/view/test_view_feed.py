"""The live view's feed, without a network: the shipped sample's batches in, the messages a viewer gets out.

``recordings/sample.mcap`` stores each producer's batches as they came over Zenoh, so replaying its
stored messages into :class:`LiveFeed` is what the view hears during a run, minus the timing.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter
from pathlib import Path

import msgpack
import pytest
from wavetele.common.batch import pack_batch

from wavetele.analysis.foxglove import json_value
from wavetele.analysis.foxglove_rules import foxglove_schema_errors
from wavetele.recording.reader import Recording
from wavetele.view.feed import Decimator, LiveFeed, level_of
from wavetele.view.logs import LogTail
from wavetele.view.server import session_layout

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample.mcap"


@pytest.fixture(scope="module")
def replayed():
    rec = Recording(SAMPLE)
    feed = LiveFeed(rec.session)
    out = []
    for m in rec.stored():
        if m.topic.rsplit("/", 2)[-2] == "alive":
            out += feed.alive(m.topic, b"true" in m.data, m.log_ns)
        else:
            out += feed.sample(m.topic, m.log_ns, m.data)
    return rec, feed, out


def test_each_station_comes_out_at_the_rate_asked_for_whole_rows_as_they_were(replayed):
    rec, _, out = replayed
    for role in ("master", "slave"):
        topic = f"/wavetele/{rec.session}/state/{role}"
        sent = [m for m in out if m.topic == topic]
        rows = {d["tick"]: d for d in rec.maps(f"state/{role}")}
        span_s = (max(d["t_ns"] for d in rows.values()) - min(d["t_ns"] for d in rows.values())) / 1e9
        assert len(rows) >= 1.9 * len(sent)  # the sample's 100 Hz in: there is something to cut
        assert len(sent) == pytest.approx(span_s * 50, abs=2), (len(sent), span_s)
        gaps = [(b.log_ns - a.log_ns) / 1e6 for a, b in itertools.pairwise(sent)]
        assert sorted(gaps)[len(gaps) // 2] == pytest.approx(20.0, abs=1.0)
        for m in sent:  # never an average: the very row of that tick, in the export's JSON form
            assert m.value == json_value("state", rows[m.value["tick"]])
            assert m.log_ns == m.value["t_ns"]


def test_truth_keeps_one_row_per_direction_and_fate_per_period(replayed):
    rec, _, out = replayed
    truth = [m.value for m in out if m.topic.endswith("/netem/truth")]
    per = Counter((v["dir"], v["fate"]) for v in truth)
    have = Counter((json_value("truth", d)["dir"], d["fate"]) for d in rec.maps("netem/truth"))
    assert set(per) == set(have)
    for k, n in per.items():
        assert n <= have[k] and n <= rec.duration_s * 50 + 2, (k, n, have[k])
    delivered = [v for v in truth if v["fate"] == "delivered"]
    assert delivered and all(v["applied_delay_s"] > 0 for v in delivered)


def test_every_schema_passes_foxglove_rules_and_every_message_has_one(replayed):
    _, feed, out = replayed
    assert {m.topic for m in out} == set(feed.schemas)
    for topic, schema in feed.schemas.items():
        assert foxglove_schema_errors(schema, schema["title"]) == [], topic
    assert sum(feed.sent.values()) == len(out)
    assert not feed.undecodable and not feed.batches_missed


def test_liveliness_is_a_log_line_on_the_sessions_one_log_topic(replayed):
    rec, feed, out = replayed
    logs = [m.value for m in out if m.topic == f"/wavetele/{rec.session}/log"]
    alive = [m for m in out if "/alive/" in m.topic]
    assert len(logs) == len(alive) > 0
    assert all(v["level"] in (2, 3) and "(liveliness)" in v["message"] and v["name"] for v in logs)
    assert feed.schemas[f"/wavetele/{rec.session}/log"]["title"] == "foxglove.Log"


def test_the_layout_plots_only_fields_the_live_schemas_declare(replayed):
    rec, feed, _ = replayed
    config = session_layout(feed)["configById"]
    paths = [p["value"] for c in config.values() for p in c.get("paths", [])]
    assert len(paths) >= 20
    for path in paths:
        m = re.match(r"^(/[^{.]+)(?:\{[^}]*\})?\.(.+)$", path)
        assert m, path
        topic, fields = m.groups()
        assert topic in feed.schemas, f"{path}: the view has no channel {topic}"
        node = feed.schemas[topic]
        for name in re.sub(r"\[\d+\]", "", fields).split("."):
            node = node["properties"][name] if "properties" in node else node["items"]["properties"][name]
        assert node["type"] in ("number", "integer"), path
    assert config["RosOut!log"]["topicToRender"] == f"/wavetele/{rec.session}/log"


NAMES = ("tick", "t_ns", "x.0", "tau_hat", "sigma")


def _state(seq: int, first_tick: int, n: int = 20, t0_ns: int = 1_700_000_000_000_000_000, tau=0.3) -> bytes:
    rows = [[k, t0_ns + k * 1_000_000, 0.001 * k, tau, -1.0] for k in range(first_tick, first_tick + n)]
    return pack_batch(seq, first_tick, NAMES, rows, [])


def test_a_field_that_is_not_a_number_yet_is_declared_and_left_out_of_the_message():
    feed = LiveFeed("s")
    out = feed.sample("wavetele/s/state/slave", 0, _state(0, 0, tau=math.nan))
    schema = feed.schemas["/wavetele/s/state/slave"]
    assert schema["properties"]["tau_hat"] == {"type": "number"}  # declared, so the layout keeps the delay plot
    assert "tau_hat" not in out[0].value and out[0].value["x"] == [0.0]
    later = feed.sample("wavetele/s/state/slave", 0, _state(1, 20))
    assert later[0].value["tau_hat"] == 0.3


def test_a_gap_in_the_batches_is_counted_and_starts_the_grid_again():
    feed = LiveFeed("s", rate_hz=100.0)
    assert len(feed.sample("wavetele/s/state/master", 0, _state(0, 0))) == 2  # 20 ms of rows at 100 Hz
    assert len(feed.sample("wavetele/s/state/master", 0, _state(3, 60))) == 2
    assert feed.batches_missed["wavetele/s/state/master"] == 2
    assert feed.sample("wavetele/s/state/master", 0, b"\x93not a batch") == []
    assert feed.undecodable["wavetele/s/state/master"] == 1


def test_meta_and_netem_state_pass_through_with_their_own_time():
    feed = LiveFeed("s")
    [m] = feed.sample("wavetele/s/netem/state", 5, msgpack.packb({"t_ns": 7, "directions": {"forward": {"fates": {"loss": 1}}}}))
    assert (m.topic, m.log_ns, m.value["directions"]["forward"]["fates"]["loss"]) == ("/wavetele/s/netem/state", 7, 1)
    [m] = feed.sample("wavetele/s/meta/slave", 5, msgpack.packb({"role": "slave", "pid": 3}))
    assert m.log_ns == 5 and feed.schemas[m.topic]["title"] == "wavetele.Meta.slave"


def test_decimator_holds_the_rate_through_jitter_and_restarts_after_a_gap_or_a_step_back():
    d = Decimator(20)
    times = [t + (3 if t % 7 else -2) for t in range(0, 10_000)]  # 1 per unit, jittered
    assert sum(d.keep("a", t) for t in times) == pytest.approx(500, abs=1)
    assert d.keep("a", 50_000)  # a gap: kept, new grid from here
    assert not d.keep("a", 50_010)
    assert d.keep("a", 100)  # the clock stepped back (a restarted producer): kept at once
    assert d.keep("b", 100)  # streams are independent
    with pytest.raises(ValueError):
        Decimator(0)


def test_log_levels_from_what_a_line_says():
    assert level_of("run: warning: processes became ready after the common start time") == "warning"
    assert level_of("Traceback (most recent call last):") == "error"
    assert level_of("record: error: writing failed") == "error"
    assert level_of("slave: 6000 ticks, 0 late") == "info"


def test_log_tail_gives_finished_lines_once_and_follows_a_new_file(tmp_path):
    (tmp_path / "master.log").write_bytes(b"one\ntwo\r\nthr")
    (tmp_path / "view.log").write_bytes(b"mine\n")
    tail = LogTail(tmp_path, skip=("view",))
    assert tail.poll() == [("master", "one"), ("master", "two")]
    assert tail.poll() == []
    with (tmp_path / "master.log").open("ab") as f:
        f.write(b"ee\nprogress 1\rprogress 2\r")
    (tmp_path / "slave.log").write_bytes(b"hello\n")
    assert tail.poll() == [("master", "three"), ("master", "progress 1"), ("master", "progress 2"), ("slave", "hello")]
    (tmp_path / "slave.log").write_bytes(b"new\n")  # replaced by a shorter file: read from its start
    assert tail.poll() == [("slave", "new")]
