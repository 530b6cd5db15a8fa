"""Recording integrity in a whole ``wavetele run`` (tests/recording covers the recorder alone).

* SIGINT or SIGTERM to ``wavetele run`` mid-run: the run stops its children in order, the
  recorder finishes the file (summary, chunk index, statistics), metrics.json is written and
  the exit code is 130; nothing the stations sent before the stop is missing from the file.
* A recorder that lags at the end of the run (frozen for 2 s around the stations' last tick):
  the stations and netem wait for it to confirm their last record before they close, so
  nothing is missing.
* A second SIGINT to ``wavetele run``: it exits at once, and kills its children first.
* A full disk at start (``run.mcap`` is ``/dev/full``): the run fails at once, saying so.
* An output folder that cannot be made: a clear error (exit 2), no traceback.

(kill -9 of the recorder inside a run, and ``wavetele recover`` on what it left, is in
test_faults_process.py, where the recovered file is also the evidence for the netem kill.)
"""

from __future__ import annotations

import json
import os
import signal
import time

import pytest
from e2e.procs import run_command, wait_for
from faults.runs import (
    ROOT,
    WAVETELE,
    children,
    sleep_until,
    start_cli_run,
    start_ns_of,
    stopped_at_exit,
    wait_children,
    write_scenario,
)
from mcap.reader import make_reader

from wavetele.recording.reader import Recording

pytestmark = [pytest.mark.e2e]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.timeout(180)
def test_a_signal_to_run_leaves_a_finished_indexed_recording(tmp_path, sig):
    sc_path = write_scenario(tmp_path / "r.toml", 30.0)
    out, session = tmp_path / "run", f"faults-{sig.name.lower()}"
    with stopped_at_exit(start_cli_run(sc_path, out, session, log=tmp_path / "run.log"), session) as run:
        kids = wait_children(session, ("master", "slave", "netem", "record"))
        sleep_until(start_ns_of(kids["master"][1]), 3.0)
        run.send_signal(sig)
        code = run.wait(timeout=120)
    log = (tmp_path / "run.log").read_text()
    assert code == 130, log
    with (out / "run.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes, "no summary or index"
    assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
    rec = Recording(out / "run.mcap")
    assert rec.metadata["recording"]["stopped_by"] in ("SIGINT", "SIGTERM")
    assert rec.metadata["recording"]["dropped_queue_full"] == "0"
    metrics = json.loads((out / "metrics.json").read_text())
    for role, key in (("master", "m2s/sent"), ("slave", "s2m/sent")):
        summary_json = json.loads((out / f"{role}.summary.json").read_text())
        assert summary_json["stopped_by"] == "SIGINT"  # run forwards a stop as SIGINT to its children
        assert rec.channels[rec.topic(key)].count == summary_json["sent"] > 2000, key
    assert metrics["processes_failed"] == []
    assert children(session) == {}, "a child outlived the run"


@pytest.mark.timeout(120)
def test_a_second_signal_to_run_exits_at_once_and_no_child_outlives_it(tmp_path):
    """Impatience (Ctrl-C twice) must not leave real-time loops spinning on their own."""
    sc_path = write_scenario(tmp_path / "r.toml", 30.0)
    session = "faults-twice"
    with stopped_at_exit(start_cli_run(sc_path, tmp_path / "run", session, log=tmp_path / "run.log"), session) as run:
        kids = wait_children(session, ("master", "slave", "netem", "record"))
        sleep_until(start_ns_of(kids["master"][1]), 1.0)
        run.send_signal(signal.SIGINT)
        time.sleep(0.05)
        run.send_signal(signal.SIGINT)
        code = run.wait(timeout=30)
        wait_for(lambda: children(session) == {}, 5.0, "every child gone")  # before stopped_at_exit cleans up
    assert code == 128 + signal.SIGINT, (tmp_path / "run.log").read_text()[-2000:]
    assert "second SIGINT, exiting now" in (tmp_path / "run.log").read_text()


@pytest.mark.timeout(180)
def test_a_recorder_that_lags_at_the_end_still_gets_every_packet(tmp_path):
    """The recorder frozen from 0.8 s before the stations' last tick until 1.2 s after it: before the
    stations and netem wait for it at their end, each station's last ~500 packets never reached the file."""
    duration, frozen_s = 8.0, 2.0
    sc_path = write_scenario(tmp_path / "r.toml", duration)
    out, session = tmp_path / "run", "faults-lag"
    with stopped_at_exit(start_cli_run(sc_path, out, session, log=tmp_path / "run.log"), session) as run:
        kids = wait_children(session, ("master", "slave", "netem", "record"))
        sleep_until(start_ns_of(kids["master"][1]), duration - 0.8)
        os.kill(kids["record"][0], signal.SIGSTOP)
        try:
            time.sleep(frozen_s)
        finally:
            os.kill(kids["record"][0], signal.SIGCONT)
        code = run.wait(timeout=120)
    log = (tmp_path / "run.log").read_text()
    assert code == 0, log
    rec = Recording(out / "run.mcap")
    for role, key in (("master", "m2s/sent"), ("slave", "s2m/sent")):
        summary_json = json.loads((out / f"{role}.summary.json").read_text())
        assert summary_json["recorded"].startswith("confirmed in"), summary_json["recorded"]
        assert rec.channels[rec.topic(key)].count == summary_json["sent"] == round(duration * 1000), key
    assert "netem: recorder confirmed in" in (out / "logs" / "netem.log").read_text()


@pytest.mark.timeout(240)
def test_a_recorder_stalled_for_five_seconds_mid_run_loses_nothing(tmp_path):
    """SIGSTOP of the recorder for 5 s in the middle of a 20 s run: what the producers publish for it waits (5 s of
    batches, about 1.5 MB a station, fit in the recorder's 8 MiB socket receive buffers; beyond them the reliable,
    BLOCK publishers hold the outboxes' threads, never the loops) and reaches it when it resumes. Within Zenoh's
    lease (10 s by default) that is by design, so the file must be complete, stream by stream."""
    duration, frozen_s = 20.0, 5.0
    sc_path = write_scenario(tmp_path / "r.toml", duration)
    out, session = tmp_path / "run", "faults-stall"
    with stopped_at_exit(start_cli_run(sc_path, out, session, log=tmp_path / "run.log"), session) as run:
        kids = wait_children(session, ("master", "slave", "netem", "record"))
        sleep_until(start_ns_of(kids["master"][1]), 6.0)
        os.kill(kids["record"][0], signal.SIGSTOP)
        try:
            time.sleep(frozen_s)
        finally:
            os.kill(kids["record"][0], signal.SIGCONT)
        code = run.wait(timeout=180)
    metrics = json.loads((out / "metrics.json").read_text())
    short = {k: v for k, v in metrics["recording"]["streams"].items() if v["missing"]}
    assert metrics["recording_complete"] and not short, short
    assert code == 0, (tmp_path / "run.log").read_text()[-2000:]
    for role in ("master", "slave"):
        summary = json.loads((out / f"{role}.summary.json").read_text())
        assert summary["outbox"]["refused"] == 0 and summary["outbox"]["failure"] is None, summary["outbox"]


@pytest.mark.timeout(120)
def test_disk_full_at_start_fails_at_once_naming_the_cause(tmp_path):
    sc_path = write_scenario(tmp_path / "r.toml", 5.0)
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.mcap").symlink_to("/dev/full")
    r = run_command(
        [*WAVETELE, "run", str(sc_path), "--out", str(out), "--quiet", "--session", "faults-full"], timeout=100, cwd=ROOT
    )
    assert r.returncode != 0
    assert "record exited before it was ready" in r.stderr and "No space left on device" in r.stderr, r.stderr[-2000:]
    assert children("faults-full") == {}


@pytest.mark.parametrize(
    "make", [lambda tmp: tmp / "a-file" / "run", lambda tmp: "/proc/wavetele-cannot-be-here"], ids=["under-a-file", "in-proc"]
)
@pytest.mark.timeout(60)
def test_an_output_folder_that_cannot_be_made_is_a_clear_error(tmp_path, make):
    (tmp_path / "a-file").write_text("not a folder")
    sc_path = write_scenario(tmp_path / "r.toml", 5.0)
    out = make(tmp_path)
    r = run_command([*WAVETELE, "run", str(sc_path), "--out", str(out), "--quiet"], timeout=50, cwd=ROOT)
    assert r.returncode == 2, f"exit {r.returncode}:\n{r.stderr[-1500:]}"
    assert "Traceback" not in r.stderr and str(out) in r.stderr, r.stderr[-1500:]
