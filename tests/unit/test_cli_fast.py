"""``--help`` stays fast: building the parser must not import numpy, Zenoh, matplotlib, mcap or msgpack.

Every command's flags live in a light ``*_args`` module and its ``func`` imports the
implementation only when it runs (``wavetele.kit.lazy``). Each help below runs in a fresh
interpreter, and the commands come from the CLI's own table, so a new command (or a nested
one, like ``scenario list``) is covered without editing this file. No timing is asserted:
the machines the suite runs on are too noisy for that.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from wavetele.cli import COMMANDS, build_parser
from wavetele.kit.lazy import LazyCommand

HEAVY = ("matplotlib", "mcap", "msgpack", "numpy", "zenoh")

# runs `wavetele <argv>` in-process, then reports on stderr which heavy packages got imported
PROBE = (
    f"HEAVY = {HEAVY!r}\n"
    + """
import json, sys
from wavetele.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
loaded = sorted({name.partition(".")[0] for name in sys.modules} & set(HEAVY))
print("PROBE " + json.dumps({"code": code, "loaded": loaded}), file=sys.stderr)
"""
)


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {name: p for a in actions for name, p in a.choices.items()}


def _command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command line that has a help of its own: (), ("sim",), ("scenario",), ("scenario", "list"), …"""
    paths = [prefix]
    for name, sub in _subparsers(parser).items():
        paths += _command_paths(sub, (*prefix, name))
    return paths


def _leaves(
    parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
) -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    subs = _subparsers(parser)
    if not subs:
        return [(prefix, parser)]
    return [leaf for name, sub in subs.items() for leaf in _leaves(sub, (*prefix, name))]


PATHS = _command_paths(build_parser())


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    # cwd outside the checkout: the installed package answers, not folders that happen to be here
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=120)


def test_the_table_is_what_the_parser_offers():
    assert set(_subparsers(build_parser())) == set(COMMANDS)
    assert len(PATHS) > len(COMMANDS)  # nested commands (scenario list, …) are found too


@pytest.mark.parametrize("path", PATHS, ids=lambda p: " ".join(p) or "wavetele")
def test_help_imports_nothing_heavy(path, tmp_path):
    r = _run([sys.executable, "-c", PROBE, *path, "--help"], tmp_path)
    probe = json.loads(r.stderr.rsplit("PROBE ", 1)[-1]) if "PROBE " in r.stderr else None
    assert probe is not None, r.stderr
    assert probe["code"] == 0, r.stderr
    assert r.returncode == 0
    assert r.stdout.startswith(f"usage: {' '.join(('wavetele', *path))}"), r.stdout[:200]
    assert "options:" in r.stdout
    assert probe["loaded"] == [], f"`{' '.join(('wavetele', *path))} --help` imported {probe['loaded']}"


def test_every_command_runs_an_implementation_that_exists():
    """The lazy ``func`` of every leaf names a function that imports (here, in-process, heavy is fine)."""
    for path, parser in _leaves(build_parser()):
        func = parser._defaults.get("func")
        assert isinstance(func, LazyCommand), f"wavetele {' '.join(path)}: func {func!r} is not lazy"
        assert callable(func.resolve()), f"wavetele {' '.join(path)}: {func.target} is not a function"


def test_lazy_command_refuses_a_malformed_target():
    with pytest.raises(ValueError, match="module:function"):
        LazyCommand("wavetele.stack.run.main")


def test_python_dash_m_wavetele(tmp_path):
    r = _run([sys.executable, "-m", "wavetele", "--help"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: wavetele")
    r = _run([sys.executable, "-m", "wavetele", "--version"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("wavetele ")
    r = _run([sys.executable, "-m", "wavetele"], tmp_path)  # no command: usage error
    assert r.returncode == 2
    assert "required: COMMAND" in r.stderr


def test_the_installed_script(tmp_path):
    script = Path(sys.executable).parent / "wavetele"
    if not script.exists():
        pytest.skip(f"no wavetele script beside {sys.executable}")
    r = _run([str(script), "scenario", "--help"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: wavetele scenario")
