"""Nothing of a ``wavetele run`` outlives a test that gives up on it."""

from __future__ import annotations

import subprocess

import pytest
from e2e.procs import WAVETELE, run_command, wait_for
from faults.runs import children

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]


def test_a_run_whose_test_times_out_leaves_no_process_behind(tmp_path):
    session = "cleanup-timeout"
    argv = [*WAVETELE, "run", "short-delay", "--duration", "60", "--out", str(tmp_path / "run"), "--quiet", "--session", session]
    with pytest.raises(subprocess.TimeoutExpired):
        run_command(argv, timeout=8)  # the stations are running by then (the common start is 5 s after the spawn)
    # subprocess.run's SIGKILL left recorder and netem running on (they have no duration), the stations for 60 s
    wait_for(lambda: children(session) == {}, 10, "every process of the run to be gone")
