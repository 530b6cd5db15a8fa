"""Whole ``wavetele run``s for fault tests: a base scenario, the run in-process or as a command, its children by pid.

Two ways to run, both the real orchestrator (``wavetele.stack.run``) with real child processes:

* :func:`run_with_actions` calls ``wavetele.stack.run.run(RunConfig)`` (what ``wavetele run`` does
  after parsing) and gives the recorder one more listen endpoint on a free 127.0.0.1 port,
  so a test thread can join the session while it runs: reconfigure netem, inject packets,
  start a replacement station. The thread learns tick 0 from the master's ``meta``.
* :func:`start_cli_run` starts ``wavetele run`` as a command; :func:`children` finds its
  children by session name in ``/proc`` and :func:`start_ns_of` reads their common start time
  from their command lines, so a test can kill one at a chosen moment of the run.

Readiness is always polled (liveliness, files, ``/proc``), never slept for.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import numpy as np
import zenoh
from e2e.procs import free_port, wait_for
from faults.injector import peer_config
from wavetele.common.keys import SessionKeys
from wavetele.common.metrics import aligned_error, stack_dofs
from wavetele.common.scenario import load_scenario

WAVETELE = [sys.executable, "-m", "wavetele.cli"]
ROOT = Path(__file__).resolve().parents[2]

# 1 kHz, the product's default mode, short delays so a fault's effect and the recovery fit in seconds;
# a sine reference keeps both devices moving, so "tracking again" means something at every instant.
BASE_SCENARIO = """
[run]
name = "faults"
description = "Fault-injection base: 1 kHz, wave-integral-id, 0.1 s each way, sine reference."
duration_s = {duration}
rate_hz = 1000.0
seed = 11

[control]
mode = "wave-integral-id"
b = 10.0
impedance_matching = true

[master]
damping_ns_m = 0.5

[operator]
kp_n_m = 50.0
kd_ns_m = 2.0

[operator.reference]
kind = "sine"
amplitude_m = 0.05
period_s = 4.0
start_s = 0.5

[identification]
window_s = 1.0
lag_max_s = 1.0

[safety]
link_timeout_s = 0.1
fade_s = 0.05

[stability]
max_position_m = 0.5

[network]
seed = 11
[network.forward.delay]
kind = "constant"
value_s = 0.1
[network.backward.delay]
kind = "constant"
value_s = 0.1
"""


def write_scenario(path: Path, duration_s: float, extra: str = "") -> Path:
    """The base scenario (plus ``extra`` TOML replacing or adding tables) as a file."""
    text = BASE_SCENARIO.format(duration=float(duration_s))
    if extra:
        text = replace_tables(text, extra)
    path.write_text(text, encoding="utf-8")
    load_scenario(path)  # fail here, not in four child processes
    return path


def replace_tables(base: str, extra: str) -> str:
    """``extra``'s tables replace the base's tables of the same name (TOML forbids defining one twice)."""
    names = {line.strip() for line in extra.splitlines() if line.strip().startswith("[")}
    out, skip = [], False
    for line in base.splitlines():
        s = line.strip()
        if s.startswith("["):
            skip = s in names
        if not skip:
            out.append(line)
    return "\n".join(out) + "\n" + extra


# --- in-process run with a test thread in the session ----------------------------------------


@dataclass
class Session:
    """What a test thread has inside a running session: a Zenoh session and the run's tick-0 time."""

    z: zenoh.Session
    keys: SessionKeys
    start_ns: int
    endpoint: str

    def at(self, t_s: float) -> None:
        """Wait until ``t_s`` seconds after tick 0 (a point in the scenario's own time, not readiness)."""
        delay = (self.start_ns + t_s * 1e9 - time.time_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)

    def now_s(self) -> float:
        return (time.time_ns() - self.start_ns) / 1e9


@dataclass
class RunResult:
    code: int
    metrics: dict
    out: Path
    session: str
    actions: object = None
    error: BaseException | None = None  # what run() raised (then code is 1 and metrics empty)


def _port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def run_with_actions(
    scenario: Path,
    out: Path,
    session: str,
    actions: Callable[[Session], object] | None = None,
    *,
    netem: bool = True,
    extra_args: dict[str, list[str]] | None = None,
) -> RunResult:
    """``wavetele run`` in this process, with ``actions(Session)`` on a thread inside the session while it runs."""
    from wavetele.stack.run import RunConfig, run

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    extra = {k: list(v) for k, v in (extra_args or {}).items()}
    extra.setdefault("record", []).extend(["--listen", endpoint])
    cfg = RunConfig(load_scenario(scenario), scenario, out, session, netem=netem, status=False, extra_args=extra)
    box: dict[str, object] = {}

    def thread() -> None:
        try:
            wait_for(lambda: _port_open(port), 30, "the recorder's extra endpoint")
            keys = SessionKeys(session)
            meta: dict = {}
            with zenoh.open(peer_config(endpoint)) as z:
                sub = z.declare_subscriber(
                    keys.meta("master"), lambda s: meta.setdefault("m", msgpack.unpackb(s.payload.to_bytes()))
                )
                wait_for(lambda: "m" in meta, 30, "the master's meta (its tick-0 time)")
                sub.undeclare()
                if actions is not None:
                    box["result"] = actions(Session(z, keys, int(meta["m"]["start_ns"]), endpoint))
        except BaseException as exc:  # handed to the main thread
            box["error"] = exc

    t = threading.Thread(target=thread, name="fault-actions", daemon=True)
    t.start()
    error = None
    try:
        code, metrics = run(cfg)
    except Exception as exc:  # e.g. the analysis at the end: the test decides whether that fails it
        code, metrics, error = 1, {}, exc
    t.join(timeout=60)
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    return RunResult(code, metrics, out, session, box.get("result"), error)


# --- wavetele run as a command, its children found by pid ------------------------------------


def start_cli_run(scenario: Path, out: Path, session: str, *args: str, log: Path | None = None) -> subprocess.Popen:
    """``wavetele run`` as a command in its own process group (stdout+stderr to ``log``)."""
    log = log or out.parent / f"{out.name}.run.log"
    with log.open("wb") as fh:
        return subprocess.Popen(
            [*WAVETELE, "run", str(scenario), "--out", str(out), "--session", session, "--quiet", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=ROOT,
        )


def cmdline(pid: int) -> list[str]:
    """A process's argv from /proc (empty once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")[:-1]
    except OSError:
        return []


def children(session: str) -> dict[str, tuple[int, list[str]]]:
    """role → (pid, argv) of the wavetele processes of ``session`` that are running now."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        argv = cmdline(int(entry))
        if "wavetele.cli" not in argv or "--session" not in argv:
            continue
        i = argv.index("wavetele.cli")
        if argv[argv.index("--session") + 1] == session and i + 1 < len(argv) and argv[i + 1] != "run":
            found[argv[i + 1]] = (int(entry), argv)
    return found


def wait_children(session: str, roles: tuple[str, ...], timeout_s: float = 30) -> dict[str, tuple[int, list[str]]]:
    box: dict = {}

    def ready() -> bool:
        box["c"] = children(session)
        return all(r in box["c"] for r in roles)

    wait_for(ready, timeout_s, f"the run's {', '.join(roles)} processes")
    return box["c"]


def start_ns_of(argv: list[str]) -> int:
    return int(argv[argv.index("--start-at-ns") + 1])


def sleep_until(start_ns: int, t_s: float) -> None:
    delay = (start_ns + t_s * 1e9 - time.time_ns()) / 1e9
    if delay > 0:
        time.sleep(delay)


def kill9(pid: int) -> int:
    """SIGKILL one process by pid; returns the wall-clock time of the kill."""
    os.kill(pid, signal.SIGKILL)
    return time.time_ns()


@contextlib.contextmanager
def stopped_at_exit(proc: subprocess.Popen, session: str | None = None) -> Iterator[subprocess.Popen]:
    """Whatever happens in the test, the run ends (SIGINT, then SIGKILL), and so does any child of ``session`` it left."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=40)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        for pid, _ in children(session).values() if session else ():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


# --- reading a run back ------------------------------------------------------------------------


@dataclass
class Tables:
    """Each station's telemetry from the MCAP as columns on its own wall clock (``t_ns``)."""

    master: dict[str, np.ndarray]
    slave: dict[str, np.ndarray]
    start_ns: int = 0
    extra: dict = field(default_factory=dict)

    def t(self, role: str) -> np.ndarray:
        return (getattr(self, role)["t_ns"] - self.start_ns) / 1e9


def read_maps(mcap: Path, keys: tuple[str, ...] = ("state/master", "state/slave", "netem/truth")) -> dict[str, list[dict]]:
    """Every map on these keys (below the session), in one pass over the file (the Recording API reads it once per key)."""
    from wavetele.recording.layout import suffix_of
    from wavetele.recording.reader import Recording

    rec = Recording(mcap)
    out: dict[str, list[dict]] = {k: [] for k in keys}
    for m in rec.raw(list(keys)):
        k = suffix_of(m.topic)
        with contextlib.suppress(Exception):  # a damaged payload is not a map: skipped, as Recording.maps does
            d = msgpack.unpackb(m.data, raw=False, strict_map_key=False)
            if isinstance(d, dict):
                out[k].append(d)
    return out


def columns(rows: list[dict], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    return {n: np.array([r.get(n, np.nan) for r in rows], dtype=float if n != "t_ns" else np.int64) for n in names}


def tables(mcap: Path, start_ns: int | None = None) -> Tables:
    """Both stations' telemetry (time order, as recorded), and netem's truth, from one pass over the file."""
    maps = read_maps(mcap)
    names = sorted({k for r in maps["state/master"][:1] + maps["state/slave"][:1] for k in r})
    m = columns(sorted(maps["state/master"], key=lambda r: r["t_ns"]), tuple(n for n in names if n in maps["state/master"][0]))
    s = columns(sorted(maps["state/slave"], key=lambda r: r["t_ns"]), tuple(n for n in names if n in maps["state/slave"][0]))
    if start_ns is None:
        start_ns = int(m["t_ns"][0] - round(m["t"][0] * 1e9))
    return Tables(m, s, start_ns, {"truth": maps["netem/truth"]})


def first_time(t: np.ndarray, cond: np.ndarray, after: float) -> float | None:
    idx = np.flatnonzero(cond & (t >= after))
    return float(t[idx[0]]) if idx.size else None


def tracking_error(series: dict[str, np.ndarray], *, signed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(t, |x_m(t − T_f) − x_s(t)|) on the master's axis, from ``Recording.series()`` (the metrics' own definition)."""
    t = np.asarray(series["master.t"], dtype=float)
    err = aligned_error(t, stack_dofs(series, "master.x"), stack_dofs(series, "slave.x"), np.asarray(series["net.fwd_delay"]))
    return t, (err[:, 0] if signed else np.abs(err[:, 0]))


def recovery_time(t: np.ndarray, err: np.ndarray, fault_end_s: float, bound: float, hold_s: float = 1.0) -> float | None:
    """Seconds after ``fault_end_s`` until ``err`` is within ``bound`` and stays there for ``hold_s``."""
    bad = ~(err <= bound)  # NaN counts as bad
    after = t >= fault_end_s
    idx = np.flatnonzero(after)
    if not idx.size:
        return None
    last_bad_before = None
    for i in idx:
        if bad[i]:
            last_bad_before = t[i]
        elif t[i] - (last_bad_before if last_bad_before is not None else fault_end_s) >= hold_s:
            start = last_bad_before if last_bad_before is not None else fault_end_s
            return max(0.0, float(start - fault_end_s))
    return None
