"""The processes' log records in the recording: a real ``wavetele run -v``, read back with the project's reader and
with the official ``mcap`` reader, exported as ``foxglove.Log``; and ``-q``/``-v`` on a real process's stderr.

Bounded in time (a 3 s run, a 1 s recorder each), 127.0.0.1 only, processes in their own groups, killed by pid.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
from pathlib import Path

import msgpack
import pytest
from e2e.procs import WAVETELE, free_port
from mcap.reader import make_reader

from wavetele.analysis.foxglove import LOG_LEVELS
from wavetele.recording.reader import Recording

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.timeout(150)]


def _run(argv: list[str], timeout: float, **kw) -> subprocess.CompletedProcess:
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, text=True, **kw)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate(timeout=10)
        pytest.fail(f"{argv[3:5]} did not end within {timeout:.0f} s:\n{err[-3000:]}")
    return subprocess.CompletedProcess(argv, p.returncode, out, err)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("logging") / "run"
    r = _run([*WAVETELE, "run", "short-delay", "--duration", "3", "--out", str(out), "--quiet", "-v"], timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


def test_every_process_s_records_are_in_the_recording(run_dir):
    rec = Recording(run_dir / "run.mcap")
    logs = [m for m in rec.messages() if m.kind == "log"]
    by_role = {m.value["name"] for m in logs}
    assert {"master", "slave", "netem", "record"} <= by_role, by_role
    for m in logs:
        v = m.value
        assert set(v) >= {"t_ns", "level", "name", "logger", "msg", "file", "line", "dropped"}, v
        assert v["logger"].startswith("wavetele.") and v["dropped"] == 0
        assert m.publish_ns == v["t_ns"] and abs(m.log_ns - v["t_ns"]) < 5e9  # stamped by the sender, heard soon after
        assert m.topic.endswith(f"/log/{v['name']}")
    texts = {(m.value["name"], m.value["level"], m.value["msg"]) for m in logs}
    assert any(n == "master" and lv == logging.INFO and t.startswith("session ") for n, lv, t in texts), texts
    assert any(n == "netem" and t.startswith("session ") for n, lv, t in texts), texts
    # the stations' closing line is logged before their session closes, and the recorder stops after them
    assert any(n == "slave" and lv == logging.INFO and " ticks, late " in t for n, lv, t in texts), texts
    for role in ("master", "slave"):
        counted = json.loads((run_dir / f"{role}.summary.json").read_text())["log"]
        mine = [m for m in logs if m.value["name"] == role]
        # every record it published is in the file, and the closing line, logged after the count
        assert counted["dropped"] == 0 and counted["published"] + 1 == len(mine), (counted, len(mine))
    assert any(n == "record" and lv == logging.DEBUG and t.startswith("new channel") for n, lv, t in texts), texts  # -v


def test_the_official_mcap_reader_reads_them(run_dir):
    with (run_dir / "run.mcap").open("rb") as f:
        reader = make_reader(f)
        topics = {c.topic: c for c in reader.get_summary().channels.values()}
        log_topics = sorted(t for t in topics if "/log/" in t)
        assert {t.rsplit("/", 1)[-1] for t in log_topics} >= {"master", "slave", "netem", "record"}
        assert all(topics[t].message_encoding == "msgpack" for t in log_topics)
        maps = [msgpack.unpackb(m.data) for _, _, m in reader.iter_messages(topics=log_topics)]
    assert maps and all(isinstance(v["msg"], str) and v["level"] in (10, 20, 30, 40, 50) for v in maps)


def test_the_export_writes_them_as_foxglove_log_on_the_one_log_topic(run_dir, tmp_path):
    out = tmp_path / "fox.mcap"
    r = _run([*WAVETELE, "export", str(run_dir / "run.mcap"), "--foxglove", "-o", str(out), "-q"], timeout=60)
    assert r.returncode == 0, r.stderr
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        (log_ch,) = [c for c in summary.channels.values() if c.topic.endswith("/log")]
        assert summary.schemas[log_ch.schema_id].name == "foxglove.Log"
        assert not [c.topic for c in summary.channels.values() if "/log/" in c.topic]  # on the one topic only
        records = [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=[log_ch.topic])]
    names = {v["name"] for _, v in records}
    assert {"master", "slave", "netem", "record"} <= names
    levels = {v["level"] for _, v in records}
    assert {LOG_LEVELS["debug"], LOG_LEVELS["info"]} <= levels
    for log_ns, v in records:
        assert log_ns == v["timestamp"]["sec"] * 10**9 + v["timestamp"]["nsec"]


@pytest.mark.parametrize(
    ("flag", "stdout_has", "stderr_has"),
    [("", "record: recording", ""), ("-q", "", ""), ("-v", "record: recording", "record: new channel")],
)
def test_quiet_silences_info_and_verbose_adds_debug_on_a_real_process(tmp_path, flag, stdout_has, stderr_has):
    port = free_port()
    zflags = ["--session", f"logq{port}", "--listen", f"tcp/127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{port}"]
    argv = [*WAVETELE, "record", "-o", str(tmp_path / "r.mcap"), "--duration", "1", *zflags, *([flag] if flag else [])]
    r = _run(argv, timeout=30)
    assert r.returncode == 0, r.stderr
    if stdout_has:
        assert stdout_has in r.stdout, r.stdout
    else:
        assert r.stdout == "", r.stdout
    if stderr_has:
        assert stderr_has in r.stderr, r.stderr
    else:
        assert "new channel" not in r.stderr and "record: recording" not in r.stderr, r.stderr
    # whatever -q says, the file still holds the recorder's own info record
    rec = Recording(tmp_path / "r.mcap")
    assert any(m.kind == "log" and m.value["msg"].startswith("record: recording") for m in rec.messages())
