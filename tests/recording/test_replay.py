"""Replay: the schedule (order, window, keys, remap), pacing, and real replays into a recorder and into a live slave."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import msgpack
import numpy as np
import pytest
from recording.conftest import SAMPLE, WAVETELE, recorder_argv, wait_for, wait_recorder

from wavetele.bench.recording import local_argv, query_status
from wavetele.bench.synth import digest
from wavetele.recording.reader import Recording
from wavetele.recording.replay import ReplayConfig, load_schedule, parse_remap, remap_key

# the recorder's own, the replay's own (their meta and log records)
NOT_REPLAYED = ["alive/*", "meta/record", "meta/replay", "log/record", "log/replay"]


def test_schedule_log_order_window_and_remap():
    rec = Recording(SAMPLE)
    cfg = ReplayConfig(SAMPLE, start_s=1.0, duration_s=0.5, keys=("m2s/*",), remap=(("wavetele/sample/", "wavetele/r/"),))
    schedule, span = load_schedule(cfg)
    assert {k for _, k, _ in schedule} == {"wavetele/r/m2s/sent", "wavetele/r/m2s/recv"}
    times = [t for t, _, _ in schedule]
    assert times == sorted(times) and times[0] >= 0 and times[-1] < 0.5e9 and span <= 0.5
    m2s = [m for m in rec.raw("m2s/*")]
    first = m2s[0].log_ns + 1_000_000_000
    assert len(schedule) == sum(1 for m in m2s if first <= m.log_ns < first + 500_000_000)


def test_schedule_publish_order_follows_the_senders_stamps():
    schedule, _ = load_schedule(ReplayConfig(SAMPLE, order="publish", keys=("m2s/sent",)))
    times = [t for t, _, _ in schedule]
    assert times == sorted(times)
    stamps = [msgpack.unpackb(data)["t"] for _, _, data in schedule]  # each packet goes out at its sender's stamp
    assert [t - times[0] for t in times] == [s - stamps[0] for s in stamps]


def test_schedule_sends_batches_as_stored_and_packets_one_by_one():
    rec = Recording(SAMPLE)
    schedule, _ = load_schedule(ReplayConfig(SAMPLE, keys=("state/master", "m2s/sent")))
    by_key: dict[str, list[bytes]] = {}
    for _, k, data in schedule:
        by_key.setdefault(k.rsplit("/", 2)[-2], []).append(data)
    assert by_key["state"] == [m.data for m in rec.stored("state/master")]
    assert by_key["m2s"] == [m.data for m in rec.raw("m2s/sent")] and len(by_key["m2s"]) > len(by_key["state"]) / 2


def test_schedule_replays_liveliness_only_as_tokens_and_never_the_recorders_meta():
    keys = {k for _, k, _ in load_schedule(ReplayConfig(SAMPLE))[0]}
    assert not any("/alive/" in k or k.endswith("meta/record") for k in keys)
    keys = {k for _, k, _ in load_schedule(ReplayConfig(SAMPLE, tokens=True))[0]}
    assert "wavetele/sample/alive/master" in keys and "wavetele/sample/alive/record" in keys


def test_remap_rules_and_bad_input():
    rules = parse_remap(["wavetele/run1/=wavetele/replay1/", "a/=b/"])
    assert remap_key("wavetele/run1/m2s/sent", rules) == "wavetele/replay1/m2s/sent"
    assert remap_key("other/x", rules) == "other/x"
    with pytest.raises(ValueError, match="FROM=TO"):
        parse_remap(["nothing"])
    with pytest.raises(ValueError, match="selects no channel"):
        load_schedule(ReplayConfig(SAMPLE, keys=("nope/*",)))
    with pytest.raises(ValueError, match="positive"):
        ReplayConfig(SAMPLE, rate=0)


def _counts_and_digests(path: Path, exclude: list[str]) -> dict[str, tuple[int, str]]:
    rec = Recording(path)
    out = {}
    for topic in rec.stored_topics:  # what a recorder wrote, batches as batches
        key = rec.channels[topic].key
        if any(Path(key).match(g) for g in exclude):
            continue
        payloads = [m.data for m in rec.stored(topic)]
        out[key] = (len(payloads), digest(iter(payloads)))
    return out


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_replay_into_a_fresh_recorder_gives_the_same_counts_and_bytes(procs, tmp_path, endpoint, zsession):
    session = "replay1"
    out = tmp_path / "replayed.mcap"
    rec = procs.start("record", recorder_argv(out, session, listen=endpoint))
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    want = _counts_and_digests(SAMPLE, NOT_REPLAYED)
    report = tmp_path / "report.json"
    procs.start(
        "replay",
        [
            *WAVETELE,
            "replay",
            str(SAMPLE),
            "--remap",
            "wavetele/sample/=wavetele/replay1/",
            "--wait-subscribers",
            "10",
            "--report",
            str(report),
            *local_argv(session, connect=[endpoint]),
        ],
    )
    assert procs.wait("replay", 60) == 0, procs.log("replay")
    total = sum(n for n, _ in want.values())
    wait_for(
        lambda: (
            (s := query_status(zs, session, 0.5))
            and s["written"]
            - s["per_key"].get(f"wavetele/{session}/meta/record", 0)
            - sum(n for k, n in s["per_key"].items() if "/alive/" in k or k.endswith(("/log/record", "/log/replay")))
            >= total
        ),
        20,
        "the replayed messages",
    )
    procs.signal("record", signal.SIGINT)
    assert procs.wait("record") == 0, procs.log("record")
    assert _counts_and_digests(out, NOT_REPLAYED) == want
    r = json.loads(report.read_text())
    assert r["messages"] == len(load_schedule(ReplayConfig(SAMPLE))[0]) > total and r["loops"] == 1  # and the packets
    assert r["recorded"].startswith("replay1 confirmed in "), r["recorded"]
    assert r["wall_s"] == pytest.approx(r["span_s"], abs=0.2)


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_start_paused_waits_for_sigusr1_and_rate_scales_time(procs, tmp_path, endpoint, zsession):
    session = "paused"
    out = tmp_path / "paused.mcap"
    rec = procs.start("record", recorder_argv(out, session, listen=endpoint, extra=("--all-keys",)))  # wave keys too
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    report = tmp_path / "report.json"
    replay = procs.start(
        "replay",
        [
            *WAVETELE,
            "replay",
            str(SAMPLE),
            "--keys",
            "m2s/sent",
            "--rate",
            "4",
            "--start-paused",
            "--remap",
            "wavetele/sample/=wavetele/paused/",
            "--wait-subscribers",
            "10",
            "--report",
            str(report),
            *local_argv(session, connect=[endpoint]),
        ],
    )
    wait_for(lambda: "paused" in procs.log("replay"), 30, "the replay to pause")
    assert str(replay.pid) in procs.log("replay")
    key = f"wavetele/{session}/m2s/sent"
    assert query_status(zs, session)["per_key"].get(key, 0) == 0
    procs.signal("replay", signal.SIGUSR1)
    assert procs.wait("replay", 30) == 0, procs.log("replay")
    wait_for(lambda: query_status(zs, session, 0.5)["per_key"].get(key, 0) == 300, 20, "300 packets")
    r = json.loads(report.read_text())
    assert r["wall_s"] == pytest.approx(r["span_s"] / 4, rel=0.2)
    assert r["error_us_p50"] < 1000


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_recorded_master_stream_drives_a_live_slave(procs, tmp_path, endpoint, zsession):
    """The slave process, fed only the recorded master packets, telemetry and liveliness token, follows them."""
    session = "sample"  # the packets carry their session: a slave only accepts them in the recorded one
    out = tmp_path / "driven.mcap"
    scenario = Path(__file__).with_name("sample_scenario.toml")
    slave = procs.start(
        "slave", [*WAVETELE, "slave", str(scenario), "--direct", "--duration", "0", *local_argv(session, listen=[endpoint])]
    )
    rec = procs.start("record", recorder_argv(out, session, connect=endpoint, extra=("--quiet",)))
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    wait_for(
        lambda: query_status(zs, session, 0.5)["per_key"].get(f"wavetele/{session}/state/slave", 0) > 0,
        30,
        "the slave's telemetry",
    )
    procs.start(
        "replay",
        [
            *WAVETELE,
            "replay",
            str(SAMPLE),
            "--keys",
            "m2s/sent",
            "--keys",
            "state/master",
            "--keys",
            "alive/master",
            "--tokens",
            "--wait-subscribers",
            "10",
            *local_argv(session, connect=[endpoint]),
        ],
    )
    assert procs.wait("replay", 60) == 0, procs.log("replay")
    procs.signal("slave", signal.SIGINT)
    assert procs.wait("slave", 30) == 0, procs.log("slave")
    assert slave.returncode == 0
    procs.signal("record", signal.SIGINT)
    assert procs.wait("record") == 0, procs.log("record")

    driven = Recording(out)
    rx = driven.array("state/slave", "rx_seq")
    x_s = driven.array("state/slave", "x")
    x_m = Recording(SAMPLE).array("state/master", "x")
    held = rx >= 0
    assert held.sum() > 150, "the slave held recorded packets for at least 1.5 s"
    assert np.ptp(rx[held]) > 150, "…and followed the stream (its held seq advanced)"
    assert np.max(np.abs(x_s)) > 0.5 * np.max(np.abs(x_m)), "the slave moved the way the recorded master did"
