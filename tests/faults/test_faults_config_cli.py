"""Bad configuration and bad files through the commands: a clear error, exit 2, and nothing half-written.

tests/unit/test_unit_config.py checks the loader's messages field by field. Here the same
mistakes go through the command line (``wavetele sim``, ``run``, ``netem``, ``analyze``,
``info``): every bounded scenario field of the reference, set just outside its bound, and an
unknown key in every table, must end in exit code 2 with a message naming the file, the key
and the bound, and must leave no output folder behind. Bad data files (a delay trace or a
jitter histogram with a bad line; a corrupt, truncated or foreign MCAP) must name the file,
the line or the reason, and what was expected.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from e2e.procs import run_command
from faults.runs import BASE_SCENARIO, ROOT, WAVETELE, replace_tables
from mcap.reader import make_reader
from wavetele.common.config import reference_rows
from wavetele.common.scenario import Scenario

from wavetele.bench.synth import synthetic_scenario, write_mcap
from wavetele.cli import main as cli
from wavetele.kit.tomlout import dumps

pytestmark = pytest.mark.timeout(120)
_BOUND = re.compile(r"\((?P<bounds>[^)]*)\)$")


def _bounded_fields() -> list[tuple[str, str, str]]:
    """(reference key, type, bound text) of every numeric field with a bound."""
    out = []
    for key, tp, *_ in reference_rows(Scenario):
        m = _BOUND.search(tp)
        if m and (tp.startswith("float") or tp.startswith("int")):
            out.append((key, tp.split()[0], m["bounds"]))
    return out


def _violation(kind: str, bounds: str) -> tuple[float | int, str]:
    """A value just outside the first bound, and the bound as the error message writes it."""
    first = bounds.split(",")[0].strip()
    sym, limit = first.split()
    x = float(limit)
    text = {">": "> ", "≥": ">= ", "<": "< ", "≤": "<= "}[sym] + limit
    value = {">": x, "≥": x - 1, "<": x, "≤": x + 1}[sym]
    return (int(value) if kind == "int" else value), text


def _nested(key: str, value) -> tuple[dict, str]:
    """``a.b(kind=k).c`` → ({"a": {"b": {"kind": "k", "c": value}}}, "a.b.c")."""
    root: dict = {}
    node = root
    parts = key.split(".")
    plain = []
    for i, part in enumerate(parts):
        name, _, kind = part.partition("(kind=")
        plain.append(name)
        if i == len(parts) - 1:
            node[name] = value
        else:
            node = node.setdefault(name, {})
            if kind:
                node["kind"] = kind.rstrip(")")
    return root, ".".join(plain)


FIELDS = _bounded_fields()


@pytest.mark.parametrize(("key", "kind", "bounds"), FIELDS, ids=[f[0] for f in FIELDS])
def test_every_bounded_field_out_of_range_is_exit_2_naming_file_key_and_bound(tmp_path, capsys, key, kind, bounds):
    value, bound_text = _violation(kind, bounds)
    data, where = _nested(key, value)
    path = tmp_path / "bad.toml"
    path.write_text(dumps(data), encoding="utf-8")
    out = tmp_path / "out"
    assert cli(["sim", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and where in err and bound_text in err, err
    assert not out.exists(), "an output folder was left behind"


TABLES = sorted({k.strip("[]") for k, tp, *_ in reference_rows(Scenario) if k.startswith("[") and "(" not in k and tp == "table"})


@pytest.mark.parametrize("table", TABLES)
def test_unknown_key_in_every_table_is_exit_2_naming_it_and_the_allowed_keys(tmp_path, capsys, table):
    data, where = _nested(f"{table}.no_such_key", 1)
    path = tmp_path / "bad.toml"
    path.write_text(dumps(data), encoding="utf-8")
    assert cli(["sim", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and f"{where}: unknown key (= 1); allowed keys here:" in err, err  # the value, too
    assert not (tmp_path / "out").exists()


# --- the real commands, as a user types them -----------------------------------------------------

BAD_TRACE = "time_s,delay_s\n0.0,0.10\n1.0,0.12\n2.0,oops\n3.0,0.11\n"
BAD_HISTOGRAM = "# value,weight\n0.001,1\n0.002,x\n"


def _sh(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return run_command([*WAVETELE, *argv], timeout=timeout, cwd=ROOT)


def _scenario_with(tmp_path: Path, extra: str) -> Path:
    """The base scenario with ``extra``'s tables, written as is (not validated: the commands must find the mistake)."""
    p = tmp_path / "sc.toml"
    p.write_text(replace_tables(BASE_SCENARIO.format(duration=5.0), extra), encoding="utf-8")
    return p


CASES = {
    "out-of-range": ("[slave]\nmass_kg = -1.0\n", ["slave.mass_kg", "-1.0", "> 0"]),
    "unknown-key": ("[run]\nduration_s = 5.0\nrate = 1000\n", ["run.rate", "unknown key", "rate_hz"]),
    "wrong-type": ("[run]\nduration_s = 5.0\nrate_hz = 'fast'\n", ["run.rate_hz", "'fast'", "expected a number"]),
    "bad-kind": ("[network.forward.loss]\nkind = 'sometimes'\n", ["network.forward.loss.kind", "'sometimes'", "'bernoulli'"]),
    "bad-trace-line": ("[network.forward.delay]\nkind = 'trace'\npath = 'trace.csv'\n", ["trace.csv", "line 4", "'oops'"]),
    "bad-histogram-line": (
        "[network.forward.jitter]\nkind = 'histogram'\npath = 'hist.csv'\n",
        ["hist.csv", "line 3", "'x'"],
    ),
}


@pytest.fixture
def bad_scenario(tmp_path, request):
    extra, must = CASES[request.param]
    (tmp_path / "trace.csv").write_text(BAD_TRACE)
    (tmp_path / "hist.csv").write_text(BAD_HISTOGRAM)
    return _scenario_with(tmp_path, extra), must


@pytest.mark.parametrize("bad_scenario", sorted(CASES), indirect=True)
@pytest.mark.parametrize("command", ["sim", "run", "netem"])
@pytest.mark.timeout(120)
def test_bad_scenarios_through_the_commands(tmp_path, bad_scenario, command):
    path, must = bad_scenario
    out = tmp_path / "out"
    if command == "sim":
        r = _sh("sim", str(path), "--out", str(out), "--quiet")
    elif command == "run":
        r = _sh("run", str(path), "--out", str(out), "--quiet", "--session", f"bad-{tmp_path.name}"[:60], timeout=90)
    else:
        r = _sh("netem", "--scenario", str(path), "--session", "bad", "--connect", "tcp/127.0.0.1:1", timeout=30)
    assert r.returncode == 2, f"exit {r.returncode}; stderr:\n{r.stderr[-2000:]}"
    for piece in must:
        assert piece in r.stderr, f"{piece!r} missing from:\n{r.stderr[-2000:]}"
    assert "Traceback" not in r.stderr
    assert not out.exists(), f"{command} left {sorted(p.name for p in out.iterdir())} behind"


@pytest.mark.parametrize("command", ["sim", "run"])
@pytest.mark.parametrize(
    ("flag", "value", "must"),
    [
        ("--duration", "-3", "--duration"),
        ("--set", "run.rate_hz=5", "run.rate_hz"),
        ("--set", "nonsense", "KEY=VALUE"),
        ("--mode", "telepathy", "telepathy"),
    ],
)
def test_bad_flags_are_exit_2_and_write_nothing(tmp_path, command, flag, value, must):
    out = tmp_path / "out"
    r = _sh(command, "paper-fig4", flag, value, "--out", str(out), "--quiet")
    assert r.returncode == 2 and must in r.stderr, r.stderr[-2000:]
    assert not out.exists()


@pytest.fixture(scope="module")
def mcaps(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("mcaps")
    good = d / "good.mcap"
    write_mcap(good, synthetic_scenario(1.0))
    data = good.read_bytes()
    files = {"good": good}
    files["truncated"] = d / "truncated.mcap"
    files["truncated"].write_bytes(data[: len(data) // 2])
    corrupt = bytearray(data)
    with good.open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2  # inside a chunk's compressed data (its CRC covers it)
    corrupt[mid : mid + 64] = bytes(64)
    files["corrupt"] = d / "corrupt.mcap"
    files["corrupt"].write_bytes(bytes(corrupt))
    files["foreign"] = d / "foreign.mcap"
    files["foreign"].write_text("time_s,delay_s\n0,1\n")
    files["empty"] = d / "empty.mcap"
    files["empty"].write_bytes(b"")
    return files


@pytest.mark.parametrize(
    ("which", "must"),
    [("truncated", "wavetele recover"), ("corrupt", "corrupt"), ("foreign", "not an MCAP file"), ("empty", "empty file")],
)
@pytest.mark.parametrize("command", ["analyze", "info"])
@pytest.mark.timeout(120)
def test_bad_recordings_name_the_file_and_write_nothing(tmp_path, mcaps, which, must, command):
    src = tmp_path / mcaps[which].name
    shutil.copy(mcaps[which], src)
    out = tmp_path / "out"
    args = ["analyze", str(src), "--out", str(out), "--quiet"] if command == "analyze" else ["info", str(src)]
    r = _sh(*args, timeout=90)
    assert r.returncode == 2, f"exit {r.returncode}: {r.stderr[-2000:]}"
    assert str(src) in r.stderr and must in r.stderr.lower() if must == "corrupt" else must in r.stderr, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert not out.exists(), "analyze left an output folder behind"
    assert src.read_bytes() == mcaps[which].read_bytes(), "the input was changed"
