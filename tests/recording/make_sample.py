"""Make ``recordings/sample.mcap``: a real multi-process run (netem, slave, master, recorder) of a small scenario.

Run from the repository root: ``.venv/bin/python tests/recording/make_sample.py``. It uses
``wavetele run`` (processes on 127.0.0.1) with ``sample_scenario.toml`` and copies the
recorder's file; the run's own outputs stay in a temporary folder.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
TARGET = HERE.parents[1] / "recordings" / "sample.mcap"
LIMIT_BYTES = 300_000


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [
            sys.executable,
            "-m",
            "wavetele.cli",
            "run",
            str(HERE / "sample_scenario.toml"),
            "--out",
            str(out),
            "--quiet",
            "--session",
            "sample",
        ]
        subprocess.run(cmd, check=True, timeout=120)
        size = (out / "run.mcap").stat().st_size
        if size > LIMIT_BYTES:
            print(f"run.mcap is {size} bytes, more than {LIMIT_BYTES}: shorten the scenario", file=sys.stderr)
            return 1
        shutil.copy(out / "run.mcap", TARGET)
    print(f"wrote {TARGET} ({size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
