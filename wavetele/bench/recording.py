"""Benchmarks of recording and replay, for ``wavetele bench`` (return dicts, print nothing).

* :func:`writer_cost`: µs per message of the writer thread's steps, in-process, without Zenoh:
  reading the stamp, and writing (chunks, zstd, indexes) with our writer and with mcap's.
* :func:`recorder_throughput`: a real ``wavetele record`` process fed by a publisher in this
  process at rising rates; the limit is the highest rate it records completely (nothing
  dropped from its queue and nothing lost on the way), and at each rate the recorder's CPU
  time per message (what it takes from the loops on a small machine).
* :func:`replay_timing`: ``wavetele replay`` of a synthetic 1 kHz session (≈ 8000 msg/s)
  into a recorder at rate 1: timing error (actual − deadline) p50/p99/max.

Everything runs on 127.0.0.1 with free ports; child processes are stopped by pid.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path

import zenoh
from mcap.writer import CompressionType, Writer

from wavetele.common.keys import SessionKeys
from wavetele.common.packets import WavePacket, encode
from wavetele.kit.zenoh_args import add_zenoh_args
from wavetele.kit.zenoh_session import declare_wave_publisher, open_session, zenoh_argv, zenoh_config
from wavetele.recording.layout import kind_of, stamp
from wavetele.recording.recorder import RecordConfig
from wavetele.recording.sample_ring import SampleRing
from wavetele.recording.writer import ChunkedWriter

__all__ = [
    "free_endpoint",
    "local_argv",
    "local_zenoh_config",
    "query_status",
    "recorder_process",
    "recorder_throughput",
    "replay_timing",
    "wait_ready",
    "writer_cost",
]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def local_zenoh_config(session: str, *, listen: list[str] | None = None, connect: list[str] | None = None) -> zenoh.Config:
    """The shared flags' configuration for a peer on 127.0.0.1 (ephemeral listen unless given)."""
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    return zenoh_config(p.parse_args(local_argv(session, listen=listen, connect=connect)))


def local_argv(session: str, *, listen: list[str] | None = None, connect: list[str] | None = None) -> list[str]:
    """Zenoh flags that reach nothing but the given endpoints (no default rendezvous another run may be using)."""
    argv = zenoh_argv(session=session, listen=listen or ["tcp/127.0.0.1:0"], connect=connect)
    return argv if connect else [*argv, "--cfg", "connect/endpoints:[]"]


def query_status(zs: zenoh.Session, session: str, timeout_s: float = 1.0) -> dict | None:
    """The recorder's live counters (``record/status``), or None if it does not answer."""
    for reply in zs.get(SessionKeys(session).record_status, timeout=timeout_s):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return None


@contextlib.contextmanager
def recorder_process(out: Path, session: str, endpoint: str, *extra: str) -> Iterator[subprocess.Popen]:
    """``wavetele record`` listening on ``endpoint``, in its own process group; SIGINT on exit, SIGKILL if it hangs."""
    argv = [
        sys.executable,
        "-m",
        "wavetele.cli",
        "record",
        "--out",
        str(out),
        "--overwrite",
        "--quiet",
        *local_argv(session, listen=[endpoint]),
        *extra,
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)


def wait_ready(zs: zenoh.Session, session: str, proc: subprocess.Popen, timeout_s: float = 20.0) -> dict:
    """Poll the recorder's status until it answers (its subscriber is declared by then)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"recorder exited with {proc.returncode}: {proc.stderr.read().decode(errors='replace')}")
        status = query_status(zs, session, 0.5)
        if status is not None:
            return status
        time.sleep(0.02)
    raise TimeoutError("recorder not ready")


CHUNK = RecordConfig.chunk_kib * 1024


def writer_cost(n: int = 100_000, repeats: int = 3) -> list[dict]:
    """µs per message of the recorder's in-process steps on a 1 kHz-like mix (half wave packets, half telemetry-sized):
    through its queue (the ring, beside the deque it replaced), reading the stamp, and writing with our
    ChunkedWriter or with mcap's Writer (medians, alternating)."""
    packet = encode(WavePacket("bench", 0, 1, 0, 0, time.time_ns(), 0.1, 0.2))
    mix = [("wavetele/bench/m2s/sent", packet), ("wavetele/bench/state/master", packet * 4)]  # telemetry ≈ 4 packets
    kinds = [kind_of(t) for t, _ in mix]

    ring_q = SampleRing(round(RecordConfig.queue_mib * 2**20))  # made once: touching 32 MiB is not a put's cost

    def ring() -> None:
        q = ring_q
        for i in range(n):
            q.put(mix[i & 1][0], i, mix[i & 1][1])
            q.get()

    def deque_() -> None:
        q = deque()
        for i in range(n):
            q.append((mix[i & 1][0], i, mix[i & 1][1]))
            q.popleft()

    def stamps() -> None:
        for i in range(n):
            stamp(kinds[i & 1], mix[i & 1][1], i)

    def writes(make) -> Callable[[], None]:
        def run() -> None:
            w = make(io.BytesIO())
            ids = [w.register_channel(t, "msgpack", 0) for t, _ in mix]
            for i in range(n):
                w.add_message(ids[i & 1], i, mix[i & 1][1], i, i)
            w.finish()

        return run

    def mcaps(out: io.BytesIO) -> Writer:
        w = Writer(out, chunk_size=CHUNK, compression=CompressionType.ZSTD)
        w.start(profile="", library="bench")
        return w

    cases = {
        "queue: SampleRing put + get": ring,
        "queue: deque append + popleft": deque_,
        "stamp (msgpack)": stamps,
        "write: ChunkedWriter": writes(lambda out: ChunkedWriter(out, chunk_size=CHUNK)),
        "write: mcap Writer": writes(mcaps),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / n * 1e6)
    ours = statistics.median(times["write: ChunkedWriter"])
    return [
        {"step": k, "us_per_msg": statistics.median(v), "over_chunked_writer": statistics.median(v) / ours}
        for k, v in times.items()
    ]


def _blast(zs: zenoh.Session, session: str, rate: float, seconds: float) -> int:
    """Publish real wave packets round-robin on the four wave keys at ``rate`` msg/s, paced per millisecond."""
    pubs = [declare_wave_publisher(zs, f"wavetele/{session}/{k}") for k in ("m2s/sent", "m2s/recv", "s2m/sent", "s2m/recv")]
    deadline = time.monotonic() + 5
    while not all(p.matching_status for p in pubs) and time.monotonic() < deadline:
        time.sleep(0.005)
    n_total = round(rate * seconds)
    start = time.perf_counter()
    sent = 0
    while sent < n_total:
        due = min(n_total, round((time.perf_counter() - start) * rate) + 1)
        while sent < due:
            pubs[sent & 3].put(encode(WavePacket(session, 0, 1, sent, sent, time.time_ns(), 0.1, 0.2)))
            sent += 1
        time.sleep(0.0005)
    for p in pubs:
        p.undeclare()
    return sent


def recorder_throughput(
    rates: tuple[float, ...] = (2_000, 5_000, 10_000, 20_000, 40_000, 80_000, 160_000),
    *,
    seconds: float = 3.0,
    queue_mib: float = 1.5,
) -> dict:
    """Offered rate → what the recorder received, wrote and dropped; ``limit_msgs_per_s`` is the highest complete rate.

    The queue is kept small (``queue_mib``, about 10 000 wave packets) so a writer slower than the offered rate
    overflows within the run instead of hiding behind a deep buffer.
    """
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate in rates:
            session = f"bench-{os.getpid()}-{int(rate)}"
            endpoint = free_endpoint()
            with (
                recorder_process(Path(tmp) / "bench.mcap", session, endpoint, "--queue-mib", str(queue_mib)) as proc,
                open_session(local_zenoh_config(session, connect=[endpoint])) as zs,
            ):
                wait_ready(zs, session, proc)
                t0, cpu0 = time.perf_counter(), _cpu_s(proc.pid)
                sent = _blast(zs, session, rate, seconds)
                offered = sent / (time.perf_counter() - t0)
                status, last, settle = None, -1, time.monotonic() + 10
                while time.monotonic() < settle:  # until the queue is drained and nothing more arrives
                    status = query_status(zs, session) or status
                    if status and status["queued"] == 0 and status["received"] == last:
                        break
                    last = status["received"] if status else -1
                    time.sleep(0.2)
                cpu = _cpu_s(proc.pid) - cpu0  # the settling's queries cost a few ms against seconds of intake
            wave = sum(n for k, n in (status or {}).get("per_key", {}).items() if kind_of(k) == "wave")
            rows.append(
                {
                    "offered_msgs_per_s": rate,
                    "published_msgs_per_s": offered,
                    "published": sent,
                    "received": (status or {}).get("received"),
                    "written_wave": wave,
                    "dropped_queue_full": (status or {}).get("dropped"),
                    "queue_high_water": (status or {}).get("high_water"),
                    "cpu_us_per_msg": cpu / sent * 1e6 if sent else None,
                    "complete": bool(status) and status["dropped"] == 0 and wave == sent,
                }
            )
    complete = [r["offered_msgs_per_s"] for r in rows if r["complete"]]
    return {"queue_mib": queue_mib, "seconds": seconds, "rows": rows, "limit_msgs_per_s": max(complete) if complete else 0.0}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used so far (``/proc/<pid>/stat``)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def replay_timing(seconds: float = 3.0, rate: float = 1.0) -> dict:
    """Replay a synthetic 1 kHz session into a recorder; the replay's timing error and the counts that arrived."""
    from wavetele.bench.synth import synthetic_scenario, write_mcap
    from wavetele.recording.replay import ReplayConfig, run

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src.mcap"
        write_mcap(src, synthetic_scenario(seconds), session="src")
        session = f"bench-replay-{os.getpid()}"
        endpoint = free_endpoint()
        with (
            recorder_process(Path(tmp) / "dst.mcap", session, endpoint) as proc,
            open_session(local_zenoh_config(session, connect=[endpoint])) as zs,
        ):
            wait_ready(zs, session, proc)
            cfg = ReplayConfig(
                src, rate=rate, remap=(("wavetele/src/", f"wavetele/{session}/"),), wait_subscribers_s=10, quiet=True
            )
            report = run(cfg, local_zenoh_config(session, connect=[endpoint]))
    return {
        "rate": rate,
        "messages": report.messages,
        "wall_s": report.wall_s,
        "achieved_msgs_per_s": report.achieved_rate,
        "intended_msgs_per_s": report.intended_rate,
        "error_us_p50": report.error_us_p50,
        "error_us_p99": report.error_us_p99,
        "error_us_max": report.error_us_max,
    }
