#!/usr/bin/env python3
"""Set up and run wavetele with nothing but Python 3.11+ (standard library only).

    python3 tasks.py run    # create .venv, install, run the main job (three processes + recorder)
    python3 tasks.py test   # create .venv, install with test extras, lint, run the whole test suite
    python3 tasks.py paper  # reproduce the paper's figures into docs/paper
    python3 tasks.py study  # run every shipped study into docs/study

Extra arguments after the task are passed on (to ``wavetele run`` or to pytest).
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / "python"


def sh(*argv: str | Path) -> None:
    print("+", " ".join(str(a) for a in argv), flush=True)
    subprocess.run([str(a) for a in argv], cwd=ROOT, check=True)


def ensure_env(extras: str) -> None:
    if sys.version_info < (3, 11):  # noqa: UP036 — this file must also run, and explain, on older Pythons
        sys.exit(f"wavetele needs Python 3.11 or newer (this is {sys.version.split()[0]})")
    if not PY.exists():
        print(f"creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    stamp = VENV / f".installed-{extras or 'base'}"
    deps = ROOT / "pyproject.toml"
    if not stamp.exists() or stamp.stat().st_mtime < deps.stat().st_mtime:
        sh(PY, "-m", "pip", "install", "--quiet", "--upgrade", "pip")
        # setuptools' default (lenient) editable mode, on purpose: `editable_mode=strict` sees no module added after
        # the install and, run from the checkout, lets ./wavetele (which has no common/) shadow its tree;
        # `editable_mode=compat` cannot map common/ to wavetele.common at all and is deprecated
        sh(PY, "-m", "pip", "install", "--quiet", "-e", f".[{extras}]" if extras else ".")
        stamp.touch()


def main(argv: list[str]) -> int:
    task, rest = (argv[0], argv[1:]) if argv else ("help", [])
    if task == "run":
        ensure_env("")
        sh(BIN / "wavetele", "run", *rest)
    elif task == "test":
        ensure_env("test")
        sh(BIN / "ruff", "check", ".")
        sh(BIN / "ruff", "format", "--check", ".")
        sh(BIN / "pytest", *rest)  # not `python -m pytest`: that would put the checkout itself on sys.path
    elif task == "paper":
        ensure_env("")
        sh(BIN / "wavetele", "paper", "--out", "docs/paper", *rest)
    elif task == "study":
        ensure_env("")
        sh(BIN / "wavetele", "study", "all", "--out", "docs/study", *rest)
    else:
        print(__doc__)
        return 0 if task in ("help", "-h", "--help") else 2
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except subprocess.CalledProcessError as exc:
        sys.exit(exc.returncode)
