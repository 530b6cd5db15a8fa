"""The transport's floor, and the stack measured against it (issue 13: a CPU budget, measured against the floor).

``floor()`` runs the wave-packet pattern alone: three bare processes on 127.0.0.1. "master" and
"slave" pace a 1 kHz loop (``Pacer``, absolute-deadline sleeps) whose body drains its ``recv``
key from a FIFO channel and puts one encoded wave packet on its ``sent`` key; "relay" receives
both ``sent`` keys with blocking receives, one thread a direction, and republishes each payload
on the matching ``recv`` key. Keys, QoS and Zenoh flags are the stack's (``SessionKeys``,
``declare_wave_publisher``, ``zenoh_config``); there is nothing else: no telemetry, status,
clock sync, liveliness or recorder. What those three use is the least the stack's traffic can
cost on this machine on this day (NOTES, "The machine under load": ≈ 0.7 cores). Each side
counts the packets it received, so a floor that lost its traffic cannot pass as cheap.

``floor(shape=True)`` adds what issue 13 itself asks of any stack beyond the wave packets, still with
empty bodies: the bare probe loop (``wavetele.kit.probe``, the stations' pacing, half a period
after them), a real recorder (``wavetele record``) taking every station's batches (its rows and its
packets as sent, ``BatchOutbox`` kicked every 20 ticks, as the stations do) and the relay's truth
batches, each station's status at the stack's rate, and a relay that holds each packet for a fixed
delay and releases it at its due time on netem's own ``ReleaseScheduler`` (arrivals taken every
2 ms, as netem takes them at long leads), one truth row per packet. One delay for both directions,
so both are due in the same millisecond and one wake-up releases them: the fewest wake-ups any
delay emulator can make. What is left between it and the stack is the stations' and netem's own
Python: the control, the identification, the link model.

``stack()`` runs ``wavetele run`` of this checkout, or of another one (an older commit, side by
side), and reads the CPU of its whole process tree from ``/proc`` every half second, so a tree
whose ``metrics.json`` has no ``cpu`` is measured the same way as this one; optionally beside N
busy loops.

``python -m wavetele.bench.floor table --seconds S`` runs the floor, the stack idle and with two
hogs (and the older tree the same way), one after another, and prints one table. The host
steals CPU and other work shares the machine: compare the rows of one table, not tables of
different days.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import random
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from wavetele.kit.cpu import STEADY_MARGIN_S, proc_stat, steady_window, ticks_to_s

__all__ = ["ProcessTree", "floor", "main", "process_name", "rounds_summary", "stack", "window_cores"]


POLL_S = 0.5  # how often stack() reads /proc
READY_TIMEOUT_S = 20.0  # a floor process that is not listening by then has failed
GO_AFTER_S = 0.5  # from the last floor process's readiness to tick 0: the declarations reach the peers
GRACE_S = 0.3  # a floor station drains its inbox this long after its last tick: packets in flight still count
INBOX_SAMPLES = 100_000  # as the stations' (``wavetele.kit.station_process``): never the bottleneck
EDGE_EARLY_S = 0.1  # the poll for the window's end is this early, so it falls inside the window however late it wakes
STACK_SLACK_S = 120.0  # ``wavetele run`` gets its duration plus this (start-up, analysis, plots) before it is killed
HOG = "while True: pass"
ROLES = ("master", "slave", "relay")
SHAPE_ROLES = (*ROLES, "record", "probe")  # the shape's floor: the same three, a recorder and the probe
SHAPE_STREAMS = {"master": "state/master", "slave": "state/slave", "relay": "netem/truth"}  # each one's batches, by key
SHAPE_DELAY_S = 0.05  # how long the shape's relay holds every packet, both ways
STATION_ORDER = ("master", "slave", "relay", "netem", "record", "view", "probe", "run")


def _say(msg: str) -> None:
    print(f"[floor] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# /proc: every process of a tree, by polling


@dataclass(frozen=True)
class _Stat:
    ppid: int
    start: int  # clock ticks after boot: with the pid, a process's identity (pids are reused)
    cpu_s: float  # utime + stime, every thread
    comm: str


def _read_stat(pid: int) -> _Stat | None:
    stat = proc_stat(pid)
    if stat is None:
        return None
    comm, fields = stat
    return _Stat(int(fields[1]), int(fields[19]), ticks_to_s(int(fields[11]) + int(fields[12])), comm)


def _tree_cpu_s(pid: int) -> float | None:
    """utime + stime + cutime + cstime: a process's own CPU and that of every descendant it (and they) reaped."""
    stat = proc_stat(pid)
    return None if stat is None else ticks_to_s(sum(int(x) for x in stat[1][11:15]))


def _cmdline(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            raw = f.read()
    except OSError:
        return []
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


def process_name(argv: Sequence[str], comm: str = "") -> str:
    """A process's name in the tables: its wavetele subcommand or module (``master``, ``record``,
    ``probe``), else its script, else its command name (``comm``)."""
    args = list(argv)
    if "-m" in args[:-1]:
        i = args.index("-m")
        module, rest = args[i + 1], args[i + 2 :]
        if module in ("wavetele", "wavetele.cli") and rest and not rest[0].startswith("-"):
            return rest[0]
        return module.rsplit(".", 1)[-1]
    if len(args) > 1 and Path(args[0]).name == "wavetele" and not args[1].startswith("-"):
        return args[1]
    if len(args) > 1 and Path(args[0]).name.startswith("python") and not args[1].startswith("-"):
        return Path(args[1]).stem
    return comm or (Path(args[0]).name if args else "?")


Key = tuple[int, int]  # (pid, start time in ticks after boot)


@dataclass
class Seen:
    """One process of the tree as last read."""

    pid: int
    name: str
    argv: list[str]
    born: float  # wall-clock seconds, from /proc's start time (10 ms resolution)
    cpu_s: float  # the latest utime + stime read
    first: float  # wall-clock time of the first reading
    last: float  # and of the latest


@dataclass
class ProcessTree:
    """Every process under ``roots`` (and each pid once seen, even if re-parented), read from ``/proc`` at each ``poll()``.

    Each pid's latest ``utime + stime`` is kept, so a process that exits between two polls loses
    at most one interval of its CPU; ``samples`` keeps every poll, for the CPU of a window.
    """

    roots: list[int]
    names: dict[int, str] = field(default_factory=dict)  # pid → a fixed name (the root, hogs)
    seen: dict[Key, Seen] = field(default_factory=dict)
    samples: list[tuple[float, dict[Key, float]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._boot = time.time() - time.clock_gettime(time.CLOCK_BOOTTIME)  # /proc's start times count from boot

    def poll(self) -> None:
        now = time.time()
        stats: dict[int, _Stat] = {}
        with os.scandir("/proc") as it:
            for entry in it:
                if entry.name.isdigit() and (s := _read_stat(int(entry.name))) is not None:
                    stats[int(entry.name)] = s
        kids: dict[int, list[int]] = {}
        for pid, s in stats.items():
            kids.setdefault(s.ppid, []).append(pid)
        todo = [*self.roots, *(pid for pid, start in self.seen if pid in stats and stats[pid].start == start)]
        tree: set[int] = set()
        while todo:
            pid = todo.pop()
            if pid not in tree and pid in stats:
                tree.add(pid)
                todo.extend(kids.get(pid, ()))
        sample: dict[Key, float] = {}
        for pid in tree:
            s = stats[pid]
            key = (pid, s.start)
            seen = self.seen.get(key)
            if seen is None:
                seen = self.seen[key] = Seen(pid, s.comm, [], self._boot + ticks_to_s(s.start), s.cpu_s, now, now)
            argv = _cmdline(pid)  # read again each time: right after a fork a child still shows its parent's
            if argv:
                seen.argv = argv
            seen.name = self.names.get(pid) or process_name(seen.argv, s.comm)
            seen.cpu_s, seen.last = s.cpu_s, now
            sample[key] = s.cpu_s
        self.samples.append((now, sample))

    def cpu_s_by_name(self) -> dict[str, float]:
        """CPU seconds per name over each process's life (up to its latest reading)."""
        out: dict[str, float] = {}
        for s in self.seen.values():
            out[s.name] = out.get(s.name, 0.0) + s.cpu_s
        return out

    def window(self, t0: float, t1: float) -> dict | None:
        return window_cores(self.samples, {k: s.name for k, s in self.seen.items()}, t0, t1)

    def alive(self) -> list[Seen]:
        """The processes seen that still exist (the same pid with the same start time)."""
        return [s for (pid, start), s in self.seen.items() if (st := _read_stat(pid)) is not None and st.start == start]


def window_cores(
    samples: Sequence[tuple[float, Mapping[Key, float]]], names: Mapping[Key, str], t0: float, t1: float
) -> dict | None:
    """Cores per name between the first sample at or after ``t0`` and the last at or before ``t1``.

    A process in both samples counts its CPU difference; one born in between all its CPU; one that
    died in between up to its last reading. None if fewer than two samples fall in the window.
    """
    inside = [(t, s) for t, s in samples if t0 <= t <= t1]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return None
    (ta, first), tb = inside[0], inside[-1][0]
    latest: dict[Key, float] = {}
    for t, s in samples:
        if t > tb:
            break
        latest.update(s)
    keys: set[Key] = set()
    for _, s in inside:
        keys.update(s)
    cores: dict[str, float] = {}
    for key in keys:
        name = names.get(key, "?")
        cores[name] = cores.get(name, 0.0) + (latest[key] - first.get(key, 0.0)) / (tb - ta)
    return {"from": ta, "to": tb, "cores": cores}


# --------------------------------------------------------------------------------------------
# child processes


def _spawn(argv: list[str], log: Path, **kw) -> subprocess.Popen:
    with log.open("ab") as fh:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, **kw)


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    """A signal to a child started in its own session, and so to its own process group (pgid = its pid)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)


def _stop(procs: Iterable[subprocess.Popen], timeout_s: float = 5.0) -> None:
    """SIGINT to each child still running, then SIGKILL to any that did not stop in time; every one reaped."""
    procs = list(procs)
    for p in procs:
        _signal_group(p, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            _signal_group(p, signal.SIGKILL)
            p.wait(timeout=5)


def _tail(log: Path, lines: int = 8) -> str:
    text = log.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-lines:] if log.exists() else []
    return "\n    ".join(text) or "(no output)"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def _sleep_until_ns(wall_ns: int) -> None:
    left = wall_ns - time.time_ns()
    if left > 0:
        time.sleep(left / 1e9)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------------------------
# the floor


def floor(seconds: float, *, rate_hz: float = 1000.0, rt_priority: int = 10, shape: bool = False) -> dict:
    """Master ⇄ relay ⇄ slave, bare: cores of each over the steady window, their total, and the packets each side received.

    Scheduled as ``wavetele run`` schedules the stack (``rt_priority``, its default): the loops at
    SCHED_FIFO ``rt_priority``, every Zenoh thread (and the relay's) one below, where permitted. A
    loop starved at normal scheduling wakes late and sends its ticks in bursts, which Zenoh
    batches: cheaper, and not what the stack's loops do. ``shape``: the issue's own parts as well
    (module docstring), with the recorder's and the probe's cores and what the recorder took in.
    """
    from wavetele.bench.soak import recorded_counts
    from wavetele.kit.cpu import CpuMeter
    from wavetele.kit.zenoh_session import EPHEMERAL, zenoh_argv
    from wavetele.stack.run import probe_argv, recorder_argv

    if seconds <= 2 * STEADY_MARGIN_S:
        raise ValueError(f"seconds must exceed {2 * STEADY_MARGIN_S:g} (the CPU window skips {STEADY_MARGIN_S:g} s at each end)")
    session = f"floor-{secrets.token_hex(4)}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    roles = SHAPE_ROLES if shape else ROLES
    procs: dict[str, subprocess.Popen] = {}
    with tempfile.TemporaryDirectory(prefix="wavetele-floor-") as tmp:
        d = Path(tmp)
        go = d / "go"
        client = zenoh_argv(session=session, listen=[EPHEMERAL], connect=[endpoint])
        try:
            for role in ("relay", "record", "slave", "master"):  # the relay first: the others connect to it
                if role == "record" and not shape:
                    continue
                if role == "record":  # the stack's recorder, as ``wavetele run`` starts it
                    procs[role] = _spawn([*recorder_argv(d / "floor.mcap", rt_priority, client), "-q"], d / "record.log")
                    continue
                zflags = zenoh_argv(session=session, listen=[endpoint]) if role == "relay" else client
                argv = [sys.executable, "-m", "wavetele.bench.floor", role, "--seconds", f"{seconds}", "--rate-hz", f"{rate_hz}"]
                argv += ["--ready", str(d / f"{role}.ready"), "--go", str(go), "--result", str(d / f"{role}.json")]
                argv += ["--rt-priority", str(rt_priority), *(["--shape"] if shape else []), *zflags]
                procs[role] = _spawn(argv, d / f"{role}.log")
                if role == "relay":
                    _wait_ready(procs, d, ["relay"])
            _wait_ready(procs, d, ["master", "slave"])
            start_ns = time.time_ns() + round(GO_AFTER_S * 1e9)
            _write_atomic(go, str(start_ns))
            if shape:  # as ``wavetele run`` starts it: half a period after the stations' deadlines
                probe = probe_argv(rate_hz, seconds, start_ns, rt_priority, d / "probe.json")
                procs["probe"] = _spawn(probe, d / "probe.log")
            _say(
                f"floor{' (the shape)' if shape else ''}: master ⇄ relay ⇄ slave at {rate_hz:g} Hz for {seconds:g} s"
                + (f", loops SCHED_FIFO {rt_priority}" if rt_priority > 0 else "")
            )
            meter = CpuMeter({role: p.pid for role, p in procs.items()})
            _sleep_until_ns(start_ns + round(STEADY_MARGIN_S * 1e9))
            meter.start()
            _sleep_until_ns(start_ns + round((seconds - STEADY_MARGIN_S) * 1e9))
            cpu = meter.stop()
            for role in ("master", "slave", *(("probe",) if shape else ())):
                code = procs[role].wait(timeout=seconds + 30)
                if code != 0:
                    raise RuntimeError(f"floor {role} exited with {code}:\n    {_tail(d / f'{role}.log')}")
            _stop([procs["relay"]])
            if shape:
                _stop([procs["record"]], timeout_s=15.0)  # it writes its index and summary at SIGINT
            results: dict[str, dict] = {}
            for role in (r for r in roles if r != "record"):
                path = d / f"{role}.json"
                if not path.exists():
                    raise RuntimeError(
                        f"floor {role} wrote no result (exit {procs[role].returncode}):\n    {_tail(d / f'{role}.log')}"
                    )
                results[role] = json.loads(path.read_text(encoding="utf-8"))
            recorded = recorded_counts(d / "floor.mcap")[0] if shape else {}
        finally:
            _stop(procs.values())
    missing = [r for r in roles if r not in cpu]
    if missing:
        raise RuntimeError(f"floor: no CPU reading for {', '.join(missing)} (gone before the window ended)")
    cores = {r: cpu[r] for r in roles}
    cores["total"] = sum(cores.values())
    m, s, r = results["master"], results["slave"], results["relay"]
    out = {
        "seconds": seconds,
        "rate_hz": rate_hz,
        "window_s": seconds - 2 * STEADY_MARGIN_S,
        "cores": cores,
        "packets": {
            "master": {"sent": m["sent"], "received": m["received"]},
            "slave": {"sent": s["sent"], "received": s["received"]},
            "relay": r["forwarded"],
        },
        "received_share": {"master": m["received"] / max(1, s["sent"]), "slave": s["received"] / max(1, m["sent"])},
        "payload_bytes": m["payload_bytes"],
        "scheduling": {role: results[role]["scheduling"] for role in ROLES},
        "loops": {
            role: {k: results[role]["loop"][k] for k in ("ticks", "lateness_us_p99", "late_share", "body_us_p50")}
            for role in ("master", "slave")
        },
    }
    if shape:
        out["shape"] = {
            "delay_s": SHAPE_DELAY_S,
            "recorded": recorded,  # messages in the recorder's file, by key: each outbox's batches
            "outboxes": {role: results[role]["outbox"] for role in SHAPE_STREAMS},
            "probe_loop": {k: results["probe"]["loop"][k] for k in ("ticks", "lateness_us_p99", "late_share")},
        }
    return out


def _wait_ready(procs: Mapping[str, subprocess.Popen], d: Path, roles: Sequence[str]) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not all((d / f"{r}.ready").exists() for r in roles):
        for r in roles:
            if procs[r].poll() is not None:
                raise RuntimeError(
                    f"floor {r} exited with {procs[r].returncode} before it was ready:\n    {_tail(d / f'{r}.log')}"
                )
        if time.monotonic() > deadline:
            raise RuntimeError(f"floor: not ready after {READY_TIMEOUT_S:g} s: {', '.join(roles)}")
        time.sleep(0.02)


def _wait_go(path: Path, stop) -> int | None:
    """Tick 0's wall-clock time, once the parent has written it; None if stopped first."""
    deadline = time.monotonic() + READY_TIMEOUT_S * 2
    while not stop.is_set() and time.monotonic() < deadline:
        with contextlib.suppress(OSError, ValueError):
            return int(path.read_text(encoding="utf-8"))
        time.sleep(0.005)
    return None


def _scheduling(priority: int, refused: str) -> str:
    return f"SCHED_FIFO {priority}" if priority > 0 and not refused else f"normal ({refused})"


def _recording(zs, keys, role: str, names: tuple[str, ...], *, with_sent: bool):
    """The shape's outbox for ``role``: the stack's (reliable batches on its record key, held until a recorder is seen)."""
    from wavetele.kit.outbox import BatchOutbox
    from wavetele.kit.record_barrier import RecorderWatch
    from wavetele.kit.zenoh_session import declare_record_publisher

    key = keys.truth if role == "relay" else keys.state(role)
    put = declare_record_publisher(zs, key).put
    return BatchOutbox(put, names, with_sent=with_sent, name=f"{role}-outbox", ready=RecorderWatch(zs, keys), kicked=with_sent)


def _run_station(args: argparse.Namespace) -> int:
    import msgpack
    from zenoh.handlers import FifoChannel

    from wavetele.common.keys import SessionKeys
    from wavetele.common.packets import M2S, S2M, WavePacket, encode
    from wavetele.common.station import MASTER_FIELDS
    from wavetele.common.telemetry import telemetry_names
    from wavetele.kit.outbox import PERIOD_S
    from wavetele.kit.pacing import Pacer, SystemClock
    from wavetele.kit.realtime import make_io_realtime, make_realtime
    from wavetele.kit.shutdown import GracefulStop
    from wavetele.kit.station_process import STATUS_EVERY_S
    from wavetele.kit.zenoh_session import declare_data_publisher, declare_wave_publisher, open_session, zenoh_config

    conf = zenoh_config(args)  # the stack's flags: peer, no multicast scouting, TX_QUEUE
    make_io_realtime(args.rt_priority)  # as the stations: Zenoh's threads one below the loop
    out_dir, in_dir, direction = ("m2s", "s2m", M2S) if args.role == "master" else ("s2m", "m2s", S2M)
    keys, clock, session = SessionKeys(args.session), SystemClock(), args.session
    incarnation = random.getrandbits(32)
    counts = {"sent": 0, "received": 0}
    with GracefulStop(args.role) as stop, open_session(conf) as zs:
        sub = zs.declare_subscriber(keys.recv(in_dir), FifoChannel(INBOX_SAMPLES))
        pub = declare_wave_publisher(zs, keys.sent(out_dir))
        inbox, put, now_ns = sub.handler, pub.put, clock.now_ns

        def body(k: int, now: int) -> bytes:
            n = 0
            while inbox.try_recv() is not None:
                n += 1
            counts["received"] += n
            x = k * 1e-3
            data = encode(WavePacket(session, direction, incarnation, k, k, now_ns(), x, 0.5 * x, x, 0.25 * x, 0.125 * x))
            put(data)
            counts["sent"] += 1
            return data

        tick, outbox = body, None
        if args.shape:  # a row of the stations' width, the packet as sent, a status at their rate; batches kicked as theirs
            names = telemetry_names(MASTER_FIELDS)
            outbox = _recording(zs, keys, args.role, names, with_sent=True).start()
            row, status_put = tuple(0.0 for _ in names), declare_data_publisher(zs, keys.status(args.role)).put
            status, status_every = msgpack.packb({"tick": 0, "late_us": 0.0, "x": 0.0}), round(args.rate_hz * STATUS_EVERY_S)
            flush_every = max(1, round(args.rate_hz * PERIOD_S))

            def shape_tick(k: int, now: int) -> None:
                outbox.sent(body(k, now))
                outbox.row(row)
                if k % status_every == 0:
                    status_put(status)
                if k % flush_every == flush_every - 1:
                    outbox.kick()

            tick = shape_tick

        _write_atomic(args.ready, str(os.getpid()))
        t0 = _wait_go(args.go, stop)
        if t0 is None:
            return 1
        pacer = Pacer(round(1e9 / args.rate_hz), clock)
        rt = make_realtime(args.rt_priority)
        pacer.run(t0, tick, n_ticks=round(args.seconds * args.rate_hz), should_stop=stop.is_set)
        end = time.monotonic() + GRACE_S
        while time.monotonic() < end:
            while inbox.try_recv() is not None:
                counts["received"] += 1
            time.sleep(0.01)
        size = len(encode(WavePacket(session, direction, incarnation, 1, 1, now_ns(), 0.1, 0.2, 0.3, 0.4, 0.5)))
        sub.undeclare()
        pub.undeclare()
        if outbox is not None:
            outbox.close()
    result = {
        "role": args.role,
        "pid": os.getpid(),
        **counts,
        "payload_bytes": size,
        "loop": pacer.stats.summary(),
        "scheduling": _scheduling(args.rt_priority, rt),
        "outbox": outbox.stats() if outbox is not None else None,
    }
    Path(args.result).write_text(json.dumps(result), encoding="utf-8")
    return 0


def _run_relay(args: argparse.Namespace) -> int:
    import zenoh
    from zenoh.handlers import FifoChannel

    from wavetele.common.keys import SessionKeys
    from wavetele.kit.realtime import make_io_realtime
    from wavetele.kit.shutdown import GracefulStop
    from wavetele.kit.zenoh_session import declare_wave_publisher, open_session, zenoh_config

    conf = zenoh_config(args)
    rt = make_io_realtime(args.rt_priority)  # as netem: its Zenoh threads, and these, below the stations' loops
    keys = SessionKeys(args.session)
    counts = {"m2s": 0, "s2m": 0}

    def forward(direction: str, handler, put) -> None:
        while True:
            try:
                sample = handler.recv()  # blocks in Zenoh, the GIL released
            except zenoh.ZError:  # closed and empty: the subscriber is gone
                return
            put(sample.payload.to_bytes())  # as netem does: the bytes in Python, then out again
            counts[direction] += 1  # one writer per key

    with GracefulStop("relay") as stop, open_session(conf) as zs:
        subs, pubs, threads = [], [], []
        for direction in ("m2s", "s2m"):
            subs.append(zs.declare_subscriber(keys.sent(direction), FifoChannel(INBOX_SAMPLES)))
            pubs.append(declare_wave_publisher(zs, keys.recv(direction)))
        if args.shape:
            lanes = [(d, sub.handler, pub.put) for d, sub, pub in zip(("m2s", "s2m"), subs, pubs, strict=True)]
            delayed = _DelayedRelay(zs, keys, lanes, counts, args.rt_priority)
            delayed.start()
        else:
            for direction, sub, pub in zip(("m2s", "s2m"), subs, pubs, strict=True):
                threads.append(
                    threading.Thread(
                        target=forward, args=(direction, sub.handler, pub.put), name=f"relay-{direction}", daemon=True
                    )
                )
            for t in threads:
                t.start()
        _write_atomic(args.ready, str(os.getpid()))
        stop.event.wait(READY_TIMEOUT_S * 2 + args.seconds + 30)  # the parent stops it with SIGINT; this is a backstop
        for sub in subs:
            sub.undeclare()
        for t in threads:
            t.join(2.0)
        outbox = delayed.stop() if args.shape else None
        for pub in pubs:
            pub.undeclare()
    prio = max(1, args.rt_priority - 1) if args.rt_priority > 0 else 0
    result = {"role": "relay", "pid": os.getpid(), "forwarded": counts, "scheduling": _scheduling(prio, rt), "outbox": outbox}
    Path(args.result).write_text(json.dumps(result), encoding="utf-8")
    return 0


class _DelayedRelay:
    """The shape's relay: each packet held ``SHAPE_DELAY_S`` and released at its due time by netem's own
    ``ReleaseScheduler``, whose thread also takes the arrivals (every netem's ``POLL_US``, its interval at leads of 4 ms and more); a truth row a packet."""

    def __init__(self, zs, keys, lanes, counts: dict[str, int], rt_priority: int):
        import zenoh

        from wavetele.netem.core import TRUTH_FIELDS
        from wavetele.netem.proxy_args import POLL_US
        from wavetele.netem.scheduler import ReleaseScheduler, WallClock

        self.now = WallClock().now_ns
        self.lanes, self.counts, self.delay_ns = lanes, counts, round(SHAPE_DELAY_S * 1e9)
        self._closed = zenoh.ZError  # what a queue raises once its subscriber is gone
        self.outbox = _recording(zs, keys, "relay", TRUTH_FIELDS, with_sent=False)
        # at the stations' priority, as netem's release thread
        self.scheduler = ReleaseScheduler(
            self._release, self.now, poll=self._poll, poll_ns=round(POLL_US * 1e3), rt_priority=rt_priority
        )

    def start(self) -> None:
        self.outbox.start()
        self.scheduler.start()

    def stop(self) -> dict:
        self.scheduler.stop(drain=True)
        self.outbox.close()
        return self.outbox.stats()

    def _release(self, batch: list) -> None:
        now, row = self.now, self.outbox.row
        for direction, put, payload, arrival, due in batch:
            put(payload)
            release = now()
            row(
                (
                    direction,
                    direction,
                    self.counts[direction],
                    1,
                    0,
                    len(payload),
                    arrival,
                    SHAPE_DELAY_S,
                    due,
                    release,
                    release - due,
                    "delivered",
                )
            )
            self.counts[direction] += 1

    def _poll(self, deadline_ns: int) -> bool:
        now, push, delay = self.now, self.scheduler.push, self.delay_ns
        while True:
            took = False
            for direction, queue, put in self.lanes:
                if now() >= deadline_ns:
                    return True
                try:
                    sample = queue.try_recv()
                except self._closed:
                    continue
                if sample is None:
                    continue
                took = True
                arrival = now()
                push(arrival + delay, (direction, put, sample.payload.to_bytes(), arrival, arrival + delay))
            if not took:
                return False


# --------------------------------------------------------------------------------------------
# the stack


def stack(
    seconds: float, *, scenario: str = "paper-fig9", hogs: int = 0, tree: str | Path | None = None, view: bool = False
) -> dict:
    """``wavetele run SCENARIO --duration S`` of this checkout (``tree=None``) or of the checkout at ``tree``,
    beside ``hogs`` busy loops (and with ``view``: ``--view 0``, the live view on a free port, no client
    connected): its process tree's CPU from /proc, and what its metrics.json says."""
    if tree is None:
        python, label = sys.executable, "this checkout"
    else:
        python, label = str(Path(tree).resolve() / ".venv" / "bin" / "python"), str(tree)
        if not Path(python).exists():
            raise FileNotFoundError(f"{python}: the other checkout needs its own .venv")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # each tree imports its own code
    hog_procs: list[subprocess.Popen] = []
    run_proc: subprocess.Popen | None = None
    meter: ProcessTree | None = None
    names: dict[int, str] = {}
    exact: float | None = None
    with tempfile.TemporaryDirectory(prefix="wavetele-stack-") as tmp:
        d = Path(tmp)
        out = d / "run"
        argv = [python, "-m", "wavetele.cli", "run", scenario, "--duration", f"{seconds:g}", "--out", str(out), "--quiet"]
        if view:
            argv += ["--view", "0"]
        try:
            for _ in range(hogs):  # at the caller's priority: no nice, no real-time
                hog_procs.append(_spawn([sys.executable, "-c", HOG], d / "hogs.log"))
            _say(f"stack: wavetele run {scenario} --duration {seconds:g} ({label}, {hogs} hog{'s' * (hogs != 1)})")
            t_begin = time.time()
            run_proc = _spawn(argv, d / "run.log", cwd=tmp, env=env)
            names.update({run_proc.pid: "run", **{h.pid: "hog" for h in hog_procs}})
            meter = ProcessTree([run_proc.pid, *(h.pid for h in hog_procs)], names)
            deadline = time.monotonic() + seconds + STACK_SLACK_S
            next_poll = 0.0
            marks: list[float] | None = None  # extra polls at the steady window's edges, once its start is known
            while True:
                if _exited(run_proc.pid):  # a zombie still: its /proc entry holds its final times
                    meter.poll()
                    exact = _tree_cpu_s(run_proc.pid)
                    break
                if time.monotonic() >= next_poll or (marks and time.time() >= marks[0]):
                    meter.poll()
                    next_poll = time.monotonic() + POLL_S
                    if marks:
                        marks = [m for m in marks if m > time.time()]
                    elif marks is None and (start_ns := _start_ns(meter)) is not None:
                        t0, t1 = _steady_window(start_ns, seconds)
                        marks = [t0, t1 - EDGE_EARLY_S]
                if time.monotonic() > deadline:
                    raise TimeoutError(
                        f"wavetele run still running after {seconds + STACK_SLACK_S:g} s:\n    {_tail(d / 'run.log')}"
                    )
                time.sleep(0.05)
            t_end = time.time()
            code = run_proc.wait()
        finally:
            if run_proc is not None and run_proc.poll() is None:
                _stop([run_proc], timeout_s=15.0)
            if meter is not None:
                for s in meter.alive():  # whatever the run started and left behind (its children have their own sessions)
                    if s.pid not in names:
                        with contextlib.suppress(ProcessLookupError):
                            os.kill(s.pid, signal.SIGKILL)
            for h in hog_procs:
                _signal_group(h, signal.SIGKILL)
                h.wait(timeout=5)
        metrics_path = out / "metrics.json"
        metrics = json.loads(metrics_path.read_text(encoding="utf-8")) if metrics_path.exists() else {}
        log_tail = _tail(d / "run.log") if code != 0 else ""
    assert meter is not None
    return _stack_result(
        meter,
        metrics,
        seconds=seconds,
        scenario=scenario,
        hogs=hogs,
        label=label,
        code=code,
        wall_s=t_end - t_begin,
        exact=exact,
        log_tail=log_tail,
    )


def _exited(pid: int) -> bool:
    """True once the child has exited, without reaping it (its /proc entry stays readable until ``wait``)."""
    return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None


def _start_ns(meter: ProcessTree) -> int | None:
    """The run's common start time, from a child's ``--start-at-ns`` (the probe's is half a period later: no matter here)."""
    for s in meter.seen.values():
        if "--start-at-ns" in s.argv[:-1]:
            with contextlib.suppress(ValueError):
                return int(s.argv[s.argv.index("--start-at-ns") + 1])
    return None


def _steady_window(start_ns: int, seconds: float) -> tuple[float, float]:
    """Wall-clock seconds of the stack's steady window: the one ``wavetele run`` reads its own ``cpu`` over."""
    begin_ns, end_ns = steady_window(start_ns, seconds)
    return begin_ns / 1e9, end_ns / 1e9


def _without_hogs(cores: Mapping[str, float]) -> tuple[dict[str, float], float]:
    mine = {k: v for k, v in cores.items() if k != "hog"}
    return {**_ordered(mine), "total": sum(mine.values())}, cores.get("hog", 0.0)


def _ordered(d: Mapping[str, float]) -> dict[str, float]:
    first = [k for k in STATION_ORDER if k in d]
    return {k: d[k] for k in [*first, *sorted(set(d) - set(first))]}


def _stack_result(
    meter: ProcessTree,
    metrics: dict,
    *,
    seconds: float,
    scenario: str,
    hogs: int,
    label: str,
    code: int,
    wall_s: float,
    exact: float | None,
    log_tail: str,
) -> dict:
    start_ns = _start_ns(meter)
    steady = meter.window(*_steady_window(start_ns, seconds)) if start_ns is not None else None
    cores, hog_cores = _without_hogs(steady["cores"]) if steady else (None, None)
    cpu_s, _ = _without_hogs(meter.cpu_s_by_name())
    rec = metrics.get("recording") or {}
    streams = rec.get("streams") or {}
    timing = metrics.get("timing")
    return {
        "tree": label,
        "scenario": scenario,
        "seconds": seconds,
        "hogs": hogs,
        "exit_code": code,
        "cores": cores,  # over the steady window wavetele run reads its own cpu over (start + margin to end − margin), from /proc
        "window_s": steady["to"] - steady["from"] if steady else None,
        "hog_cores": hog_cores,
        "whole_run": {
            "wall_s": wall_s,
            "cpu_s": cpu_s,  # each process's latest reading: one that exits loses up to POLL_S of its CPU
            "cores": {k: v / wall_s for k, v in cpu_s.items()},
            "cpu_s_exact": exact,  # the run's own and its reaped descendants' CPU, read as it exited
        },
        "metrics_cpu": metrics.get("cpu") or None,
        "recording_complete": metrics.get("recording_complete"),
        "missing": {k: v.get("missing") for k, v in streams.items()} if streams else None,
        "timing": timing,
        "stations": _stations(metrics),
        "log_tail": log_tail,
    }


def _stations(metrics: dict) -> dict:
    """Each station's ticks run, skipped and packets sent, from its summary in metrics.json: a loop that fell
    behind skips ticks and sends fewer packets than the floor's, which makes the stack look cheaper per second."""
    out = {}
    for role in ("master", "slave"):
        summary = metrics.get(role)
        if isinstance(summary, dict):
            loop = summary.get("loop") or {}
            out[role] = {"ticks": loop.get("ticks"), "skipped": loop.get("skipped_ticks"), "sent": summary.get("sent")}
    return out


# --------------------------------------------------------------------------------------------
# the table


def _fmt_cores(cores: Mapping[str, float] | None) -> str:
    if not cores:
        return "—"
    return " ".join(f"{k} {v:.2f}" for k, v in cores.items() if k != "total")


def _row(name: str, res: dict, floor_total: float | None) -> dict:
    if "packets" in res:  # a floor: the bare one, or the shape's
        total = res["cores"]["total"]
        pk = res["packets"]
        lost = (pk["slave"]["sent"] - pk["master"]["received"]) + (pk["master"]["sent"] - pk["slave"]["received"])
        ticks = f"{pk['master']['sent']} {pk['slave']['sent']}"
        missing = f"{lost} packets"
        if "shape" in res:  # and the batches each outbox published that are not in the recorder's file
            sh = res["shape"]
            gone = sum(sh["outboxes"][r]["batches"] - sh["recorded"].get(k, 0) for r, k in SHAPE_STREAMS.items())
            missing += f", {gone} batches"
        return {
            "case": name,
            "total": total,
            "ratio": total / floor_total if floor_total else 1.0,
            "procs": _fmt_cores(res["cores"]),
            "missing": missing,
            "p99": "—",
            "late": "—",
            "body": _bodies(res.get("loops") or {}),
            "metrics": "—",
            "ticks": ticks,
        }
    cores = res.get("cores")
    total = cores["total"] if cores else None
    procs = _fmt_cores(cores)
    if res.get("hogs"):
        procs += f"  (hogs {res['hog_cores']:.2f})" if res.get("hog_cores") is not None else ""
    missing = res.get("missing")
    miss = "—" if missing is None else str(sum(v or 0 for v in missing.values()))
    if res.get("recording_complete") is False:
        miss += " (incomplete)"
    timing = res.get("timing") or {}
    p99, late = _vs_probe(timing, "p99_vs_probe"), _vs_probe(timing, "late_share_vs_probe")
    mcpu = res.get("metrics_cpu") or {}
    st = res.get("stations") or {}
    ticks = " ".join(str(st[r].get("sent")) for r in ("master", "slave") if r in st) or "—"
    return {
        "case": name + ("" if res.get("exit_code") == 0 else f" (exit {res.get('exit_code')})"),
        "total": total,
        "ratio": total / floor_total if total is not None and floor_total else None,
        "procs": procs,
        "missing": miss,
        "p99": p99,
        "late": late,
        "body": _bodies(timing),
        "metrics": f"{mcpu['total']:.2f}" if "total" in mcpu else "—",
        "ticks": ticks,
    }


def _vs_probe(timing: Mapping[str, dict], key: str) -> str:
    """Each station's ratio to the probe (``p99_vs_probe`` or ``late_share_vs_probe``) as ``m ×r s ×r``."""
    return (
        " ".join(
            f"{r[0]} ×{timing[r][key]:.2f}"
            for r in ("master", "slave")
            if isinstance(timing.get(r), dict) and timing[r].get(key) is not None
        )
        or "—"
    )


def _bodies(loops: Mapping[str, dict]) -> str:
    """Each station's median tick body (µs): the floor's is its empty loop's transport calls alone."""
    return (
        " ".join(
            f"{r[0]} {loops[r]['body_us_p50']:.0f}"
            for r in ("master", "slave")
            if isinstance(loops.get(r), dict) and loops[r].get("body_us_p50") is not None
        )
        or "—"
    )


_COLUMNS = (
    ("case", "case"),
    ("total", "cores"),
    ("ratio", "× floor"),
    ("procs", "per process (cores)"),
    ("missing", "records missing"),
    ("p99", "station p99 vs probe"),
    ("late", "late share vs probe"),
    ("body", "tick body p50 µs"),
    ("metrics", "metrics.json cpu"),
    ("ticks", "packets sent m s"),
)


def summary_rows(runs: Mapping[str, dict]) -> list[dict]:
    """One row per run (the floor first): total cores, the ratio to the floor, per process, records missing, p99 vs probe."""
    floor_total = runs["floor"]["cores"]["total"] if "floor" in runs else None
    return [_row(name, res, floor_total) for name, res in runs.items()]


def rounds_summary(rounds: Sequence[Mapping[str, dict]]) -> list[dict]:
    """One row per case over rounds run one after another: each case's ratio to its own round's floor, the median
    of those (``ratio``) and their range (``ratios``); the other columns from the round whose ratio is that median
    (the lower one of an even count), so a row's per-process figures are one real run's."""
    per_round = [summary_rows(r) for r in rounds]
    out = []
    for i, row in enumerate(per_round[0]):
        rows = [r[i] for r in per_round]
        ranked = sorted((r for r in rows if r["ratio"] is not None), key=lambda r: (r["ratio"], r["total"]))
        if not ranked:
            out.append({**row, "ratios": "—"})
            continue
        chosen = ranked[(len(ranked) - 1) // 2]  # the floor's own row (ratio 1 in every round): its median total
        lo, hi = ranked[0]["ratio"], ranked[-1]["ratio"]
        spread = f"{lo:.2f}–{hi:.2f}" if len(ranked) > 1 else f"{lo:.2f}"
        missing = sorted({r["missing"] for r in rows})
        out.append({**chosen, "ratios": f"{spread} ({len(ranked)})", "missing": " / ".join(missing)})
    return out


def table(rows: Mapping[str, dict]) -> str:
    """The rows (floor first) as a text table: cores over the steady window, and the run's own verdicts."""
    floor_total = rows["floor"]["cores"]["total"] if "floor" in rows else None
    cells = []
    for name, res in rows.items():
        r = _row(name, res, floor_total)
        r["total"] = "—" if r["total"] is None else f"{r['total']:.2f}"
        r["ratio"] = "—" if r["ratio"] is None else f"×{r['ratio']:.2f}"
        cells.append([r[key] for key, _ in _COLUMNS])
    heads = [h for _, h in _COLUMNS]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    line = lambda cs: " | ".join(c.ljust(w) for c, w in zip(cs, widths, strict=True)).rstrip()  # noqa: E731
    return "\n".join([line(heads), "-+-".join("-" * w for w in widths), *(line(c) for c in cells)])


def _table_main(args: argparse.Namespace) -> int:
    rows: dict[str, dict] = {}
    rows["floor"] = floor(args.seconds)
    _say(f"floor: {rows['floor']['cores']['total']:.2f} cores")
    rows["floor, the shape"] = floor(args.seconds, shape=True)
    _say(f"floor, the shape: {rows['floor, the shape']['cores']['total']:.2f} cores")
    cases = [("stack", None)] + ([("old", args.old_tree)] if args.old_tree else [])
    for prefix, tree in cases:
        for hogs, what, view in ((0, "idle", False), (0, "idle, live view", True), (args.hogs, "hogged", False)):
            if view and tree is not None:
                continue  # an older tree may have no live view
            res = stack(args.seconds, scenario=args.scenario, hogs=hogs, tree=tree, view=view)
            rows[f"{prefix} {what}"] = res
            total = (res.get("cores") or {}).get("total")
            _say(f"{prefix} {what}: exit {res['exit_code']}, " + ("no steady window" if total is None else f"{total:.2f} cores"))
    text = table(rows)
    pk = rows["floor"]["packets"]
    margin = min(STEADY_MARGIN_S, args.seconds / 10)
    print(
        f"cores over each run's steady window (tick 0 + {margin:g} s to its end − {margin:g} s; the floor ±{STEADY_MARGIN_S:g} s), "
        f"{args.seconds:g} s runs, {args.scenario}; hogged: {args.hogs} busy loops beside the stack, not counted"
    )
    print(text)
    print(
        f"floor packets: master received {pk['master']['received']} of {pk['slave']['sent']}, slave {pk['slave']['received']} "
        f"of {pk['master']['sent']}; relay forwarded {pk['relay']['m2s']} m2s, {pk['relay']['s2m']} s2m; "
        f"{rows['floor']['payload_bytes']} B a packet"
    )
    if args.json:
        doc = {
            "machine": {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count()},
            "date": time.strftime("%Y-%m-%d %H:%M"),
            "seconds": args.seconds,
            "scenario": args.scenario,
            "rows": rows,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from wavetele.kit.zenoh_args import add_zenoh_args

    p = argparse.ArgumentParser(prog="python -m wavetele.bench.floor", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    t = sub.add_parser("table", help="the floor, then the stack idle and hogged (and an older tree): one table")
    t.add_argument("--seconds", type=float, default=20.0, metavar="S", help="length of each run (default 20)")
    t.add_argument("--scenario", default="paper-fig9", help="the stack's scenario (default paper-fig9)")
    t.add_argument("--hogs", type=int, default=2, metavar="N", help="busy loops beside the hogged runs (default 2)")
    t.add_argument("--old-tree", type=Path, metavar="PATH", help="another checkout (with its own .venv), run the same way")
    t.add_argument("--json", type=Path, metavar="FILE", help="write every result here")
    t.set_defaults(func=_table_main)
    for role in ROLES:
        r = sub.add_parser(role, help=f"(internal) the floor's {role} process")
        r.add_argument("--seconds", type=float, required=True)
        r.add_argument("--rate-hz", type=float, default=1000.0)
        r.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the loop (0: normal scheduling)")
        r.add_argument("--ready", type=Path, required=True, help="written once listening")
        r.add_argument("--go", type=Path, required=True, help="holds tick 0's wall-clock time (ns) once the parent writes it")
        r.add_argument("--result", type=Path, required=True, help="the counts, written at the end")
        r.add_argument("--shape", action="store_true", help="with the issue's own parts (see the module's docstring)")
        add_zenoh_args(r, listens_on_rendezvous=role == "relay")  # the relay connects to nobody; the stations to it
        r.set_defaults(func=_run_relay if role == "relay" else _run_station, role=role)
    args = p.parse_args(argv)
    if args.command == "table" and (args.seconds <= 2 * STEADY_MARGIN_S or args.hogs < 0):
        p.error(f"--seconds must exceed {2 * STEADY_MARGIN_S:g} and --hogs must not be negative")
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
