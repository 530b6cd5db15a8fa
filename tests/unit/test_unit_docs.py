"""The docs must not go stale.

The scenario reference in docs/ is generated from the code; README is the front door: its links,
its length, the two commands at its top, the subcommands it names and its Python example are
checked here, and so are the paths and functions docs/architecture.md names. Everything is read
from the source files (``ast``, text), nothing is imported or run but the README example.
"""

import ast
import itertools
import re
import tomllib
from pathlib import Path

import pytest
from wavetele.common.scenario import reference_table

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
README_MAX_LINES = 260
QUICK_START_LINES = 40
QUICK_START = ("python3 tasks.py run", "python3 tasks.py test")
# the first folder of a path that names something in this repository (a key such as `m2s/sent` does not)
TOP_LEVEL = ("common", "master", "slave", "netem", "wavetele", "tests", "docs", "recordings")
TOP_FILES = ("tasks.py", "pyproject.toml", "README.md")

_FENCE = re.compile(r"^```[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)
_CODE_SPAN = re.compile(r"`([^`\n]+)`")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _prose(text: str) -> str:
    """The text without fenced blocks and code spans (where brackets are TOML, not links)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def _code(text: str) -> list[str]:
    """Every code span and every line of every fenced block."""
    spans = _CODE_SPAN.findall(_FENCE.sub("", text))
    lines = [line for block in _FENCE.findall(text) for line in block.splitlines()]
    return spans + lines


def broken_links(text: str, base: Path) -> list[str]:
    """Relative link targets (anchors dropped) that name no file or folder under ``base``."""
    bad = []
    for target in _LINK.findall(_prose(text)):
        if "://" in target or target.startswith(("#", "mailto:")):
            continue
        path = target.split("#", 1)[0]
        if path and not (base / path).exists():
            bad.append(target)
    return bad


def repo_paths(text: str) -> list[str]:
    """Code spans (and words of fenced blocks) that name a file or folder of this repository."""
    words = _CODE_SPAN.findall(_FENCE.sub("", text)) + [w for b in _FENCE.findall(text) for w in b.split()]
    out = []
    for w in words:
        w = w.split("::", 1)[0].rstrip(":,;.")
        if not w or any(c in w for c in " <>…{}$()=") or "://" in w:
            continue
        if w in TOP_FILES or ("/" in w and w.split("/", 1)[0] in TOP_LEVEL):
            out.append(w)
    return out


def missing_paths(paths: list[str]) -> list[str]:
    return [p for p in paths if _resolve(p) is None]


def _resolve(path: str) -> Path | None:
    """The file a documented path names now (a pending move's source stands in for its destination)."""
    if "*" in path:
        return next(ROOT.glob(path), None)
    for p in (path,):
        if p is not None and (ROOT / p).exists():
            return ROOT / p
    return None


def _defined(tree: ast.Module) -> dict[str, set[str]]:
    """Names defined anywhere in a module (key ""), and the methods of each class (key: the class)."""
    names: dict[str, set[str]] = {"": set()}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names[""].add(node.name)
        if isinstance(node, ast.ClassDef):
            names[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                if isinstance(t, ast.Name):
                    names[""].add(t.id)
    return names


def named_functions(text: str) -> list[tuple[str, str]]:
    """(file, name) pairs the text states: a table row's `file` cell and the `names` in the next
    cell, and "`name` in `file`" / "`name` (`file`)" anywhere."""
    pairs = []
    for line in text.splitlines():
        cells = line.split("|")
        for left, right in itertools.pairwise(cells):
            files = re.fullmatch(r"\s*`([\w/]+\.py)`\s*", left)
            if files:
                pairs += [(files[1], n) for n in re.findall(r"`([A-Za-z_][\w.]*)`", right)]
    pairs += re.findall(r"`([A-Za-z_][\w.]*)` (?:in |\()`([\w/]+\.py)`", text)
    return [(f, n) if f.endswith(".py") else (n, f) for f, n in pairs]


def undefined_functions(pairs: list[tuple[str, str]]) -> list[str]:
    bad = []
    trees: dict[Path, dict[str, set[str]]] = {}
    for file, name in pairs:
        path = _resolve(file)
        if path is None:
            bad.append(f"{file} (no such file)")
            continue
        if path not in trees:
            trees[path] = _defined(ast.parse(_text(path)))
        names = trees[path]
        *owner, leaf = name.split(".")
        ok = leaf in names.get(owner[-1], set()) if owner else leaf in names[""]
        if not ok:
            bad.append(f"{file}: {name}")
    return bad


def cli_subcommands() -> set[str]:
    """The keys of ``COMMANDS`` in wavetele/cli.py, read from its syntax tree (not imported)."""
    tree = ast.parse(_text(ROOT / "wavetele" / "cli.py"))
    for node in ast.walk(tree):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == "COMMANDS" for t in targets) and isinstance(node.value, ast.Dict):
            return {k.value for k in node.value.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)}
    raise AssertionError("wavetele/cli.py has no COMMANDS = {…} table any more: update this test")


def mentioned_subcommands(text: str) -> set[str]:
    return {m for code in _code(text) for m in re.findall(r"(?<![\w/.-])wavetele ([a-z][a-z-]*)", code)}


def tasks_branches() -> dict[str, set[str]]:
    """tasks.py's tasks (``task == "…"`` in ``main``) and the string constants each branch uses."""
    tree = ast.parse(_text(ROOT / "tasks.py"))
    main = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main")
    out: dict[str, set[str]] = {}
    for node in ast.walk(main):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare) and isinstance(node.test.left, ast.Name):
            test = node.test
            if test.left.id == "task" and isinstance(test.ops[0], ast.Eq) and isinstance(test.comparators[0], ast.Constant):
                body = ast.Module(body=node.body, type_ignores=[])
                out[test.comparators[0].value] = {
                    c.value for c in ast.walk(body) if isinstance(c, ast.Constant) and isinstance(c.value, str)
                }
    return out


# --- the scenario reference -------------------------------------------------------------------


def test_scenario_reference_is_up_to_date():
    doc = (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8")
    assert reference_table() in doc, "regenerate with: wavetele scenario reference > docs/scenario-reference.md"


def test_every_scenario_key_is_documented():
    undocumented = [line.split("|")[1].strip() for line in reference_table().splitlines()[2:] if line.rstrip().endswith("|  |")]
    assert not undocumented, f"keys without a doc string: {undocumented}"


# --- README ------------------------------------------------------------------------------------


def test_readme_python_example_runs_on_the_sample_recording(capsys):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(block.replace("recordings/sample.mcap", str(ROOT / "recordings" / "sample.mcap")), "README.md", "exec"), scope)
    assert scope["x_s"].size > 0 and "slave.x" in scope["series"]
    assert capsys.readouterr().out.strip(), "the loop over messages printed nothing"


def test_readme_is_short():
    n = len(_text(README).splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES}): move detail into docs/"


def test_readme_starts_with_the_two_commands():
    top = "\n".join(_text(README).splitlines()[:QUICK_START_LINES])
    for command in QUICK_START:
        assert command in top, f"{command!r} is not in README's first {QUICK_START_LINES} lines"


def test_tasks_py_runs_the_tasks_readme_names():
    branches = tasks_branches()
    named = set(re.findall(r"python3 tasks\.py ([a-z]+)", _text(README)))
    assert {"run", "test"} <= named
    assert not named - branches.keys(), f"README names tasks tasks.py does not have: {sorted(named - branches.keys())}"
    # as README describes them: `run` is `wavetele run`, `test` is ruff (check, format --check), then pytest
    assert {"wavetele", "run"} <= branches["run"], branches["run"]
    assert {"ruff", "check", "format", "--check", "pytest"} <= branches["test"], branches["test"]


def test_every_subcommand_readme_names_exists():
    real = cli_subcommands()
    named = mentioned_subcommands(_text(README))
    assert len(named) >= 10, f"found too few `wavetele …` in README to trust the parse: {sorted(named)}"
    assert not named - real, f"README names subcommands wavetele/cli.py does not have: {sorted(named - real)}"


def test_readme_lists_every_subcommand():
    missing = cli_subcommands() - mentioned_subcommands(_text(README))
    assert not missing, f"README's command table lacks: {sorted(missing)}"


@pytest.mark.parametrize(
    "page",
    [README, *sorted((ROOT / "docs").glob("*.md"))],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_relative_links_point_to_files(page):
    bad = broken_links(_text(page), page.parent)
    assert not bad, f"{page.relative_to(ROOT)} links to files that do not exist: {bad}"


def test_readme_paths_exist():
    paths = repo_paths(_text(README))
    assert len(paths) >= 5
    assert not missing_paths(paths), f"README names paths that do not exist: {missing_paths(paths)}"


@pytest.mark.parametrize("page", sorted((ROOT / "docs").glob("*.md")), ids=lambda p: str(p.relative_to(ROOT)))
def test_files_the_docs_name_exist(page):
    """Every page: a repository file or folder named in a code span (`common/x.py`, `docs/`) exists.
    Fenced blocks are left out: their paths are a command's outputs and examples."""
    paths = [w for w in repo_paths(_FENCE.sub("", _text(page))) if re.search(r"\.\w+$|/$", w)]
    assert not missing_paths(paths), f"{page.relative_to(ROOT)} names files that do not exist: {missing_paths(paths)}"


# --- docs/architecture.md ----------------------------------------------------------------------


def test_architecture_paths_exist():
    paths = repo_paths(_text(ARCHITECTURE))
    assert len(paths) >= 30, f"found too few paths to trust the parse: {paths}"
    assert not missing_paths(paths), f"docs/architecture.md names paths that do not exist: {missing_paths(paths)}"


def test_architecture_functions_exist():
    pairs = named_functions(_text(ARCHITECTURE))
    assert len(pairs) >= 25, f"found too few (file, function) pairs to trust the parse: {pairs}"
    bad = undefined_functions(pairs)
    assert not bad, f"docs/architecture.md names functions the files do not define: {bad}"


def test_architecture_package_dir_is_pyproject_s():
    mapping = tomllib.loads(_text(ROOT / "pyproject.toml"))["tool"]["setuptools"]["package-dir"]
    text = _text(ARCHITECTURE)
    for package, folder in mapping.items():
        if package != folder:
            assert f"`{folder}/`" in text and f"`{package}`" in text, f"{folder}/ → {package} is not described"


# --- the checkers themselves catch what they are for --------------------------------------------


def test_the_checkers_can_fail(tmp_path):
    (tmp_path / "here.md").write_text("x")
    assert broken_links("[a](here.md) [b](gone.md#x) [c](https://x.org/y) `[d](not-a-link.md)`", tmp_path) == ["gone.md#x"]
    assert repo_paths("`common/nope.py`, `m2s/sent`, `wavetele/<session>/`, `tasks.py`") == ["common/nope.py", "tasks.py"]
    assert missing_paths(["common/nope.py", "tasks.py", "common/scenarios/paper-fig*.toml"]) == ["common/nope.py"]
    assert undefined_functions([("common/packets.py", "encode"), ("common/packets.py", "SequenceGate.nope")]) == [
        "common/packets.py: SequenceGate.nope"
    ]
    assert named_functions("| 1 | `common/packets.py` | `decode` | `WavePacket` in `common/packets.py` |") == [
        ("common/packets.py", "decode"),
        ("common/packets.py", "WavePacket"),
    ]
    assert mentioned_subcommands("`wavetele nosuch --x` and wavetele prose, `wavetele/<s>/m2s`") == {"nosuch"}
