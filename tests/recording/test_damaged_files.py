"""Truncated and corrupt files: every reader names the file and says how to recover; recover keeps what was flushed."""

from __future__ import annotations

import shutil
import subprocess

import pytest
from mcap.reader import make_reader
from recording.conftest import WAVETELE

from wavetele.recording.layout import McapSink
from wavetele.recording.mcap_file import RecordingError, SalvageReport, salvage
from wavetele.recording.reader import Recording
from wavetele.recording.recover import recover


def _flushed_file(path, *, chunks: int = 4, per_chunk: int = 50, tail: int = 20) -> list[bytes]:
    """A recorder's file killed mid-chunk: ``chunks`` flushed chunks, then ``tail`` messages never flushed."""
    sink = McapSink.create(path)
    payloads = []
    for i in range(chunks * per_chunk + tail):
        data = f"payload {i}".encode()
        sink.write("wavetele/s/m2s/sent", 1_000 + i, data)
        payloads.append(data)
        if i % per_chunk == per_chunk - 1 and i < chunks * per_chunk:
            sink.flush()
    sink.metadata("meta/master", {"role": "master"})
    sink.attachment("scenario.toml", "application/toml", b"[run]\n", 5)
    sink.output.close()  # what the OS has when the process dies: the flushed chunks and records, not the open chunk
    return payloads


@pytest.fixture
def killed(tmp_path):
    path = tmp_path / "killed.mcap"
    payloads = _flushed_file(path)
    return path, payloads


def test_truncated_file_error_names_the_file_and_the_recover_command(killed):
    path, _ = killed
    with pytest.raises(RecordingError) as err:
        Recording(path)
    text = str(err.value)
    assert str(path) in text and "truncated" in text and f"wavetele recover {path} -o" in text


@pytest.mark.parametrize("command", [["info"], ["analyze", "--quiet"], ["export", "--foxglove"], ["replay"]])
def test_every_cli_tool_refuses_a_truncated_file_with_the_hint(killed, command):
    path, _ = killed
    res = subprocess.run([*WAVETELE, command[0], str(path), *command[1:]], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert str(path) in res.stderr and "wavetele recover" in res.stderr


@pytest.mark.parametrize(
    ("content", "message"), [(b"", "empty file"), (b"hello world, not mcap at all", "no MCAP magic"), (None, "no such file")]
)
def test_not_an_mcap_file(tmp_path, content, message):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        Recording(path)


def test_corrupt_chunk_in_a_finished_file(tmp_path, synth_file):
    path = tmp_path / "corrupt.mcap"
    data = bytearray(synth_file.read_bytes())
    with synth_file.open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 64] = bytes(64)
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError) as err:
        sum(1 for _ in Recording(path).raw())
    assert str(path) in str(err.value) and "wavetele recover" in str(err.value)


def test_recover_keeps_everything_up_to_the_last_flush(killed, tmp_path):
    path, payloads = killed
    fixed = tmp_path / "fixed.mcap"
    result = recover(path, fixed)
    assert result.messages == 200 and not result.source.finished
    assert result.metadata == 1 and result.attachments == 1
    rec = Recording(fixed)
    assert [m.data for m in rec.raw()] == payloads[:200]
    assert rec.metadata["meta/master"] == {"role": "master"}
    assert rec.metadata["recovery"]["messages"] == "200"
    assert rec.attachments == {"scenario.toml": b"[run]\n"}


@pytest.mark.parametrize("cut", [0.3, 0.55, 0.8, 0.999])
def test_recover_any_cut_point(tmp_path, synth_file, cut):
    """A file cut anywhere (even mid-record) gives a valid file holding a prefix of the messages."""
    path = tmp_path / "cut.mcap"
    data = synth_file.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    report = SalvageReport()
    n_salvaged = sum(1 for _ in salvage(path, report))
    assert n_salvaged > 0 and report.stopped_by and report.good_bytes < report.size_bytes
    fixed = tmp_path / "fixed.mcap"
    result = recover(path, fixed)
    original = [m.data for m in Recording(synth_file).stored()]
    kept = [m.data for m in Recording(fixed).stored()]
    assert result.messages == len(kept) > 0
    assert set(kept) <= set(original)
    with fixed.open("rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(kept)


def test_recover_cli_reports_the_count_and_refuses_to_overwrite_its_input(killed, tmp_path):
    path, _ = killed
    res = subprocess.run(
        [*WAVETELE, "recover", str(path), "-o", str(tmp_path / "out.mcap")], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert "recovered 200 messages" in res.stdout
    copy = tmp_path / "same.mcap"
    shutil.copy(path, copy)
    res = subprocess.run([*WAVETELE, "recover", str(copy), "-o", str(copy)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "must differ" in res.stderr
