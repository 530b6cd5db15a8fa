"""The import rules between the layers (docs/architecture.md): CLI and tools → processes → process kit → common.

Read from the source with ``ast`` (nothing is imported), over every module the build maps under ``wavetele.``.
"""

from __future__ import annotations

import ast
import importlib.util
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# each package and the packages it may import (besides itself, and the ``wavetele`` root for ``__version__``),
# built layer on layer: common → process kit → recording and the processes → analysis → simulator and the live view
# → tools → CLI
_KIT = {"wavetele.common", "wavetele.kit"}
_PROCESSES = {"wavetele.master", "wavetele.slave", "wavetele.netem"}
_ANALYSIS = _KIT | {"wavetele.recording", "wavetele.analysis"}
_SIM = _ANALYSIS | _PROCESSES | {"wavetele.sim"}
_VIEW = _ANALYSIS | {"wavetele.view"}  # the live view: the export's schemas and layout, fed from Zenoh
ALLOWED = {
    "wavetele.common": set(),
    "wavetele.kit": {"wavetele.common"},
    "wavetele.recording": _KIT,
    **{p: _KIT for p in _PROCESSES},
    "wavetele.analysis": _KIT | {"wavetele.recording"},
    "wavetele.view": _ANALYSIS,
    "wavetele.sim": _SIM,
    "wavetele.stack": _SIM | _VIEW,
    "wavetele.study": _SIM,
    "wavetele.bench": _SIM | _VIEW | {"wavetele.stack", "wavetele.study"},
    "wavetele.cli": _KIT,  # it names the commands' modules as strings, imported when one runs
    "wavetele.__main__": {"wavetele.cli"},
}
# the stations' step code is part of the pure core: no transport, no files, no clocks
PURE = ("wavetele.common", "wavetele.master.station", "wavetele.slave.station")
IMPURE_MODULES = ("zenoh", "mcap", "wavetele.kit", "wavetele.recording")


def _modules() -> dict[str, Path]:
    """Every module of the distribution by its import name, from pyproject's package-dir."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    out: dict[str, Path] = {}
    for package, folder in dirs.items():
        base = ROOT / folder
        for path in base.rglob("*.py"):
            rel = path.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([package, *parts])
            if (
                name.startswith("wavetele.")
                and package == "wavetele"
                and parts
                and parts[0] in ("common", "master", "slave", "netem")
            ):
                continue  # mapped separately
            out.setdefault(name, path)
    return out


def _imports(path: Path, name: str) -> set[str]:
    """What a module imports at run time (``if TYPE_CHECKING:`` blocks are for annotations only)."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module if not node.level else ".".join([*name.split(".")[: -node.level], node.module]))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return found


def _package(module: str) -> str | None:
    return next((p for p in sorted(ALLOWED, key=len, reverse=True) if module == p or module.startswith(p + ".")), None)


def test_every_import_goes_down_the_layers():
    bad = []
    for name, path in _modules().items():
        mine = _package(name)
        if mine is None:
            continue
        for target in _imports(path, name):
            theirs = _package(target)
            if theirs is None or theirs == mine or target == "wavetele":
                continue
            if theirs not in ALLOWED[mine]:
                bad.append(f"{name} imports {target}")
    assert not bad, "imports against the layering:\n" + "\n".join(sorted(bad))


def test_the_pure_core_imports_no_transport_no_recording_no_process_kit():
    bad = [
        f"{n} imports {t}"
        for n, p in _modules().items()
        if n.startswith(PURE)
        for t in _imports(p, n)
        if t.split(".")[0] in ("zenoh", "mcap") or t.startswith(IMPURE_MODULES[2:])
    ]
    assert not bad, bad


def test_no_import_cycles_between_modules():
    mods = _modules()
    graph = {n: {t for t in _imports(p, n) if t in mods and t != n} for n, p in mods.items()}
    # a module importing its own package's __init__ is not a cycle of logic; drop package edges to ancestors
    for n, targets in graph.items():
        graph[n] = {t for t in targets if not n.startswith(t + ".")}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_checks_can_fail():
    assert _package("wavetele.kit.pacing") == "wavetele.kit" and "wavetele.stack" not in ALLOWED["wavetele.kit"]
    assert _imports(Path(__file__), "tests.unit.test_layering") >= {"ast", "tomllib"}


def test_one_import_name_per_module():
    """The folders the project keeps at the top are importable only as ``wavetele.*``: in the build, and here."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert all(p == "wavetele" or p.startswith("wavetele.") for p in setuptools["packages"]), setuptools["packages"]
    assert all(p.startswith("wavetele") for p in setuptools["package-dir"])
    for top in ("common", "master", "slave", "netem"):
        assert importlib.util.find_spec(top) is None, f"{top} is importable outside wavetele.{top} in the test process"
        assert importlib.util.find_spec(f"wavetele.{top}") is not None
