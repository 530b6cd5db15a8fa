"""The main job beside a foreign CPU load: stress-ng (Debian's, not ours) busy on both cores while the stack runs.

The host this runs on is shared and steals CPU, so timing is judged only against the bare probe loop that
``wavetele run`` starts beside the stations in the same run, never against an absolute bound.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator

import pytest
from e2e.procs import WAVETELE, run_command

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

STRESS_NG = shutil.which("stress-ng")
RUN_S = 20.0  # the main job's scenario, shortened: startup, the run and its analysis take about 35 s

# Each loop's p99 lateness and late share against the probe's, beside `stress-ng --cpu 2` (2026-12-24, three runs):
# 0.65–1.37 and 0.94–1.21; with every loop at normal priority (`--rt-priority 0`), probe included, 1.58–1.73 and
# 2.05–2.53. A station that alone lost its real-time priority or fell behind its peers' pace reads several times the
# probe; the bound leaves the noise of a quiet probe (p99 of 80 µs, where a station's own body is 60–80 µs) room.
MAX_VS_PROBE = 4.0
# a quiet probe may have no late tick at all in a run: its late share counts from one in a thousand ticks (20 here)
LATE_SHARE_FLOOR = 1e-3


@contextlib.contextmanager
def stress_ng(cpus: int, seconds: float) -> Iterator[dict]:
    """``stress-ng --cpu N`` at the caller's priority for at most ``seconds``; after the block the dict holds the CPU
    seconds its workers took (``os.wait4``'s rusage of stress-ng, which reaps them) and the wall time it ran."""
    started = time.monotonic()
    proc = subprocess.Popen(
        [STRESS_NG, "--cpu", str(cpus), "--timeout", f"{seconds:.0f}s", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    used: dict = {}
    try:
        yield used
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)  # stress-ng stops its workers and reaps them on SIGTERM
        deadline = time.monotonic() + 10
        while (reaped := os.wait4(proc.pid, os.WNOHANG))[0] == 0:
            if time.monotonic() > deadline:
                os.killpg(proc.pid, signal.SIGKILL)
                reaped = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        proc.returncode = os.waitstatus_to_exitcode(reaped[1])  # reaped here: Popen must not wait for it again
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # a worker that outlived its parent
        used.update(cpu_s=reaped[2].ru_utime + reaped[2].ru_stime, wall_s=time.monotonic() - started)


@pytest.mark.skipif(STRESS_NG is None, reason="stress-ng is not installed (CI installs it: apt-get install stress-ng)")
def test_the_main_job_beside_stress_ng_keeps_every_record_and_the_probes_pace(tmp_path):
    out = tmp_path / "run"
    with stress_ng(2, RUN_S + 40) as load:
        time.sleep(0.5)  # the workers busy before the stack starts
        r = run_command([*WAVETELE, "run", "paper-fig9", "--duration", f"{RUN_S:g}", "--out", str(out), "--quiet"], timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((out / "metrics.json").read_text())

    # the load was real: the hogs had the cores the stack left them (about 1.2 of 2 in the runs measured)
    assert load["cpu_s"] / load["wall_s"] > 0.5, load

    # every stream whole: what each producer counted is in the file
    streams = m["recording"]["streams"]
    assert m["recording_complete"] is True and streams
    for key, s in streams.items():
        assert s["missing"] == 0 and s["recorded"] == s["produced"] > 0, (key, s)
    n = round(RUN_S * 1000)
    assert streams["state/master"]["produced"] == streams["state/slave"]["produced"] == n

    # the loops kept their rate, and their timing is the bare probe's within the host's noise
    t, probe = m["timing"], m["timing"]["probe"]
    for role in ("master", "slave"):
        loop = m[role]["loop"]
        assert loop["ticks"] == n and loop["skipped_ticks"] == 0, (role, loop)
        assert t[role]["p99_vs_probe"] <= MAX_VS_PROBE, (role, t[role], probe)
        assert t[role]["late_share"] <= MAX_VS_PROBE * max(probe["late_share"], LATE_SHARE_FLOOR), (role, t[role], probe)
    assert t["netem"]["p99_vs_probe"] <= MAX_VS_PROBE, (t["netem"], probe)
