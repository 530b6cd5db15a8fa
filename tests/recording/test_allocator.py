"""The recorder restarts itself with glibc's allocator for every object (wavetele.allocator), keeping its pid."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from wavetele.allocator import reexec_with_malloc

_CHILD = """
import os, sys
from wavetele.allocator import reexec_with_malloc
print(os.getpid(), os.environ.get("PYTHONMALLOC"), sys.argv[1:], flush=True)
reexec_with_malloc("{module}", "record")
"""


@pytest.mark.timeout(30)
def test_a_process_started_as_the_command_comes_back_with_pythonmalloc_and_its_pid(tmp_path):
    module = tmp_path / "child_mod.py"
    module.write_text(_CHILD.format(module="child_mod"))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONMALLOC"}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), *sys.path])
    out = subprocess.run([sys.executable, "-m", "child_mod", "record", "--x", "1"], env=env, capture_output=True,
                         text=True, timeout=20, check=True).stdout.split("\n")  # fmt: skip
    first, second = out[0].split(" ", 2), out[1].split(" ", 2)
    assert first[0] == second[0]  # the same process
    assert first[1:] == ["None", "['record', '--x', '1']"] and second[1:] == ["malloc", "['record', '--x', '1']"]
    assert out[2] == ""  # and no third start


def test_an_in_process_call_with_other_arguments_is_left_alone(monkeypatch):
    monkeypatch.delenv("PYTHONMALLOC", raising=False)
    monkeypatch.setattr(sys, "argv", ["pytest", "-q"])
    monkeypatch.setattr(os, "execve", lambda *a: pytest.fail(f"re-exec'd: {a}"))
    reexec_with_malloc("wavetele.cli", "record")
