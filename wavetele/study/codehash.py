"""The hash of the code a study run executes, read from the installed source files (not ``__version__``).

A run's stored result is only as good as the code that made it: the hash is part of every
run's key, so a changed control law reruns the study, and a worker whose hash differs from
the client's is refused. It covers the static import closure of :mod:`wavetele.study.task`
(every ``import`` in those modules, function-level ones included, read with ``ast``, nothing
executed), the package ``__init__`` files on the way, and the whole of ``wavetele.common`` with
its data (the core, whose scheme registry is filled by name, and the shipped scenarios and σ
table). Modules a run never reaches (the report, figures, the real-time stack) are left out,
so redrawing a figure does not rerun a study. ``tests/study/test_study_task.py`` checks that
every ``wavetele`` module a run really imports is covered.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
from pathlib import Path

__all__ = ["ROOT_MODULES", "WHOLE_PACKAGES", "code_hash", "source_files"]

ROOT_MODULES = ("wavetele.study.task",)  # what a worker runs
WHOLE_PACKAGES = ("wavetele.common",)  # hashed entirely, with their data files
DATA_SUFFIXES = (".py", ".toml", ".json")


def _origin(name: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _imports(path: Path, name: str, is_package: bool) -> set[str]:
    """Every ``wavetele`` module ``path`` may import (``from a import b`` also tries the module ``a.b``)."""
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                up = parts[: len(parts) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return {m for m in found if m == "wavetele" or m.startswith("wavetele.")}


def source_files() -> dict[str, Path]:
    """The files the hash covers, by a name that does not depend on where they are installed."""
    files: dict[str, Path] = {}
    for package in WHOLE_PACKAGES:
        origin = _origin(package)
        assert origin is not None, f"{package} is not installed"
        base = origin.parent
        for path in sorted(base.rglob("*")):
            if path.suffix in DATA_SUFFIXES and "__pycache__" not in path.parts and path.is_file():
                files[f"{package}/{path.relative_to(base).as_posix()}"] = path
    todo = list(ROOT_MODULES)
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]  # the packages imported on the way
        if any(name == p or name.startswith(p + ".") for p in WHOLE_PACKAGES):
            continue
        path = _origin(name)
        if path is None:
            continue  # an attribute, not a module (``from wavetele.x import function``)
        files[name] = path
        todo += sorted(_imports(path, name, path.name == "__init__.py"))
    return dict(sorted(files.items()))


@functools.cache
def code_hash() -> str:
    """16 hex digits of SHA-256 over the covered files' names and contents (computed once per process)."""
    h = hashlib.sha256()
    for name, path in source_files().items():
        data = path.read_bytes()
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()[:16]
