"""The recorder as a real process: what several publishers published is what the file holds; stops, kills, bad paths.

Publishers are ``python -m wavetele.bench.synth`` processes, each publishing one role's keys
of the same deterministic synthetic session (master, slave, netem: the real stations and
link model), so the recorder must hear three peers — the "slave" listens on the test's
endpoint as the rendezvous, the others and the recorder connect to it and reach each other
by gossip, as with the shared default flags.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest
from mcap.reader import make_reader
from recording.conftest import SYNTH, WAVETELE, recorder_argv, wait_for, wait_recorder

from wavetele.bench.recording import local_argv, query_status
from wavetele.bench.synth import digest, synthetic_samples, synthetic_scenario
from wavetele.kit.tomlout import dumps
from wavetele.recording.layout import kind_of
from wavetele.recording.reader import Recording

pytestmark = pytest.mark.e2e


def _start_publishers(
    procs,
    tmp_path,
    session: str,
    endpoint: str,
    duration_s: float,
    roles_per_process: list[list[str]],
    *,
    first_listens: bool = False,
) -> int:
    """Publisher processes for these roles, all with one start time; the first is the rendezvous if ``first_listens``."""
    start_ns = time.time_ns() + 3_000_000_000
    for i, roles in enumerate(roles_per_process):
        rendezvous = first_listens and i == 0
        listen = [endpoint] if rendezvous else None
        connect = None if rendezvous else [endpoint]
        procs.start(
            f"synth{i}",
            [
                *SYNTH,
                "--roles",
                *roles,
                "--duration",
                str(duration_s),
                "--start-at-ns",
                str(start_ns),
                "--report",
                str(tmp_path / f"report{i}.json"),
                *local_argv(session, listen=listen, connect=connect),
            ],
        )
    return start_ns


def _reports(tmp_path, n: int) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for i in range(n):
        out.update(json.loads((tmp_path / f"report{i}.json").read_text()))
    return out


def _wait_written(zs, session: str, expected: dict[str, int], timeout_s: float = 20.0) -> dict:
    def done():
        status = query_status(zs, session, 0.5)
        return status if status and all(status["per_key"].get(k, 0) >= n for k, n in expected.items()) else None

    return wait_for(done, timeout_s, f"the recorder to write {sum(expected.values())} messages")


@pytest.mark.timeout(90)
def test_three_publishers_everything_published_is_in_the_file(procs, tmp_path, endpoint, zsession):
    session = "roundtrip"
    out = tmp_path / "rt.mcap"
    roles = [["slave"], ["master"], ["netem"]]
    _start_publishers(procs, tmp_path, session, endpoint, 2.0, roles, first_listens=True)
    rec = procs.start("record", recorder_argv(out, session, connect=endpoint))
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    for i in range(len(roles)):
        assert procs.wait(f"synth{i}", 60) == 0, procs.log(f"synth{i}")
    published = _reports(tmp_path, len(roles))
    _wait_written(zs, session, {k: v["count"] for k, v in published.items()})
    procs.signal("record", signal.SIGINT)
    assert procs.wait("record") == 0, procs.log("record")
    assert "dropped 0 (queue full)" in procs.log("record")

    recording = Recording(out)
    for key, want in published.items():
        payloads = [m.data for m in recording.stored(key)]
        assert len(payloads) == want["count"] > 0, key
        assert digest(iter(payloads)) == want["sha256"], f"bytes differ on {key}"
    keys = {c.key for c in recording.channels.values()}
    assert {"alive/master", "alive/slave", "alive/netem", "alive/record"} <= keys
    assert {"meta/master", "meta/slave", "meta/netem", "recording"} <= set(recording.metadata)
    assert recording.metadata["recording"]["dropped_queue_full"] == "0"
    assert recording.attachments["scenario.toml"].decode() == dumps(synthetic_scenario(2.0).to_dict())
    first = next(recording.messages("m2s/sent"))  # rebuilt from the master's batches: its time is the send stamp
    assert first.publish_ns == first.log_ns == first.value.send_ns
    batch = next(recording.stored("state/master"))
    assert batch.log_ns > first.log_ns  # the batch arrived after the tick that sent the packet


@pytest.mark.timeout(60)
def test_sigterm_finishes_the_file_with_summary_and_index(procs, tmp_path, endpoint, zsession):
    session = "term"
    out = tmp_path / "term.mcap"
    rec = procs.start("record", recorder_argv(out, session, listen=endpoint))
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    _start_publishers(procs, tmp_path, session, endpoint, 1.0, [["master", "slave", "netem"]])
    assert procs.wait("synth0", 40) == 0, procs.log("synth0")
    published = _reports(tmp_path, 1)
    _wait_written(zs, session, {k: v["count"] for k, v in published.items()})
    procs.signal("record", signal.SIGTERM)
    assert procs.wait("record") == 0, procs.log("record")
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes and summary.statistics is not None
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    for key, want in published.items():
        assert counts[key] == want["count"]
    assert Recording(out).metadata["recording"]["stopped_by"] == "SIGTERM"


@pytest.mark.timeout(90)
def test_sigkill_then_recover_keeps_everything_up_to_the_last_flush(procs, tmp_path, endpoint, zsession):
    session = "kill"
    out, fixed = tmp_path / "kill.mcap", tmp_path / "fixed.mcap"
    duration = 5.0
    rec = procs.start("record", recorder_argv(out, session, listen=endpoint))
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    start_ns = _start_publishers(procs, tmp_path, session, endpoint, duration, [["master", "slave", "netem"]])
    wait_for(lambda: time.time_ns() > start_ns + 3_500_000_000, 30, "3.5 s of the session", 0.05)
    killed_ns = time.time_ns()
    procs.signal("record", signal.SIGKILL)
    assert procs.wait("record") == -signal.SIGKILL
    with pytest.raises(ValueError, match="wavetele recover"):
        Recording(out)
    res = procs.start("recover", [*WAVETELE, "recover", str(out), "-o", str(fixed)])
    assert procs.wait("recover") == 0, procs.log("recover")
    assert "recovered" in procs.log("recover")

    recovered = Recording(fixed)
    sc = synthetic_scenario(duration)
    expected: dict[str, list] = {}
    for s in synthetic_samples(sc, session=session, t0_ns=start_ns):
        if kind_of(s.key) in ("wave", "state", "truth"):
            expected.setdefault(s.key, []).append(s)
    flushed_by_ns = killed_ns - 1_500_000_000  # flush every second, plus margin for the kill's timing
    for key, samples in expected.items():
        got = [m.data for m in recovered.stored(key)]
        assert got == [s.payload for s in samples[: len(got)]], f"{key}: recovered messages are not a prefix of what was sent"
        must_have = sum(1 for s in samples if s.t_ns < flushed_by_ns)
        assert len(got) >= must_have > 0, (
            f"{key}: {len(got)} recovered, {must_have} were published more than 1.5 s before the kill"
        )
    assert recovered.metadata["recovery"]["source_finished"] == "false"
    assert res.returncode == 0


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("make_out", "extra", "message"),
    [
        (lambda tmp: tmp / "a-file" / "x.mcap", (), "cannot create its folder"),
        (lambda tmp: tmp / "exists.mcap", (), "already exists"),
        (lambda tmp: "/dev/full", ("--overwrite",), "No space left on device"),
        (lambda tmp: tmp / "x.mcap", ("--min-free-mib", "1e12"), "MiB free"),
    ],
)
def test_unwritable_output_fails_at_start_with_a_clear_message(procs, tmp_path, make_out, extra, message):
    (tmp_path / "a-file").write_text("not a folder")
    (tmp_path / "exists.mcap").write_bytes(b"keep me")
    out = make_out(tmp_path)
    rec = procs.start("record", recorder_argv(out, "bad", extra=extra))
    assert procs.wait("record", 30) == 2
    log = procs.log("record")
    assert str(out) in log and message in log
    assert "recording wavetele/" not in log  # it never got as far as subscribing
    assert (tmp_path / "exists.mcap").read_bytes() == b"keep me"
    assert rec.returncode == 2


@pytest.mark.timeout(90)
def test_include_and_exclude_choose_what_is_stored_once_each(procs, tmp_path, endpoint, zsession):
    """Overlapping includes store a key once, excludes win over includes, explicit includes decide alive/* too."""
    session = "filters"
    out = tmp_path / "filtered.mcap"
    filters = ["--include", "state/*", "--include", "*/master", "--include", "meta/*", "--include", "alive/master"]
    filters += ["--exclude", "state/slave", "--exclude", "wavetele/filters/meta/netem"]  # relative or whole, alike
    argv = [*WAVETELE, "record", "-o", str(out), *local_argv(session, listen=[endpoint]), *filters]
    rec = procs.start("record", argv)
    zs = zsession(session)
    wait_recorder(zs, session, rec)
    _start_publishers(procs, tmp_path, session, endpoint, 1.0, [["master", "slave", "netem"]])
    assert procs.wait("synth0", 40) == 0, procs.log("synth0")
    published = _reports(tmp_path, 1)
    _wait_written(zs, session, {"wavetele/filters/state/master": published["wavetele/filters/state/master"]["count"]})
    procs.signal("record", signal.SIGINT)
    assert procs.wait("record") == 0, procs.log("record")

    recording = Recording(out)
    keys = {c.key for c in recording.channels.values()}
    assert {"state/master", "meta/master", "meta/slave", "alive/master"} <= keys
    assert not keys & {"state/slave", "netem/truth", "netem/state", "meta/netem", "alive/slave", "alive/netem"}, keys
    want = published["wavetele/filters/state/master"]
    payloads = [m.data for m in recording.stored("state/master")]  # covered by two includes, stored once
    assert len(payloads) == want["count"] > 0
    assert digest(iter(payloads)) == want["sha256"]
    assert json.loads(recording.metadata["recording"]["excluded"]) == [
        "wavetele/filters/state/slave",
        "wavetele/filters/meta/netem",
    ]


def test_a_bad_key_expression_is_refused_before_anything_starts(tmp_path):
    out = tmp_path / "x.mcap"
    r = subprocess.run(
        [*WAVETELE, "record", "-o", str(out), "--include", "state//x", *local_argv("bad")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert "--include" in r.stderr and "state//x" in r.stderr and "not a Zenoh key expression" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()
