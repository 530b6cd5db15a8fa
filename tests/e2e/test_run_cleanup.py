"""Nothing of a ``wavetele run`` outlives it: not when a test gives up on it, not when it is killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from e2e.procs import WAVETELE, run_command, wait_for
from faults.runs import children, cmdline, start_cli_run, wait_children

from wavetele.recording.reader import Recording

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]


def _of(out: Path) -> list[int]:
    """The pids of the processes whose command line names the run's folder: all its children, the probe included."""
    return [int(e) for e in filter(str.isdigit, os.listdir("/proc")) if any(str(out) in a for a in cmdline(int(e)))]


def test_a_run_whose_test_times_out_leaves_no_process_behind(tmp_path):
    session = "cleanup-timeout"
    argv = [*WAVETELE, "run", "short-delay", "--duration", "60", "--out", str(tmp_path / "run"), "--quiet", "--session", session]
    with pytest.raises(subprocess.TimeoutExpired):
        run_command(argv, timeout=8)  # the stations are running by then (the common start is 5 s after the spawn)
    # subprocess.run's SIGKILL left recorder and netem running on (they have no duration), the stations for 60 s
    wait_for(lambda: children(session) == {}, 10, "every process of the run to be gone")


def test_a_run_killed_with_sigkill_stops_its_children_and_the_recording_is_closed(tmp_path):
    session, out = "cleanup-kill9", tmp_path / "run"
    run = start_cli_run("short-delay", out, session, "--duration", "60")
    try:
        wait_children(session, ("record", "netem", "slave", "master"))
        time.sleep(8)  # the stations start 5 s after the spawn: about 3 s of them recorded
        os.kill(run.pid, signal.SIGKILL)  # nothing of the run's own shutdown runs
        run.wait(timeout=5)
        # each child had asked the kernel for SIGHUP at its parent's death: its graceful stop
        wait_for(lambda: not _of(out), 30, "every child of the killed run to stop (the probe too)")
    finally:
        for pid in _of(out):
            os.kill(pid, signal.SIGKILL)
    rec = Recording(out / "run.mcap")  # closed by the recorder itself, with its summary: no recovery needed
    counts = {c.key: c.count for c in rec.channels.values()}
    assert counts.get("state/master", 0) > 0 and counts.get("m2s/sent", 0) > 0, counts
