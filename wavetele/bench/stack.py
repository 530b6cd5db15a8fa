"""Real-time measurements of the process stack, for ``wavetele bench``.

* loop lateness of master and slave at 1 kHz with netem and the recorder running, and the
  same run without the recorder (its effect on the loops);
* one-way latency of a wave packet master → slave through the stack (no netem) beside raw
  Zenoh pub/sub of the same payload between two processes, in the same run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from wavetele.common.scenario import load_scenario, shipped_path
from wavetele.stack.run import RunConfig, free_port, run

__all__ = ["loop_lateness", "one_way_latency", "raw_zenoh_latency"]


def _stack_run(seconds: float, *, record: bool, netem: bool, out: Path) -> dict:
    sc = load_scenario("short-delay")
    sc = replace(sc, run=replace(sc.run, duration_s=seconds))
    cfg = RunConfig(
        sc, shipped_path("short-delay"), out, f"bench-{int(time.time() * 1e3) % 10**9}", netem=netem, record=record, status=False
    )
    code, metrics = run(cfg)
    summaries = {role: json.loads((out / f"{role}.summary.json").read_text()) for role in ("master", "slave")}
    return {"exit_code": code, "metrics": metrics, **summaries}


def loop_lateness(seconds: float = 20.0) -> tuple[list[dict], list[dict]]:
    """Master and slave loop timing with netem, with and without the recorder (one row per role and case),
    and netem's release lateness per direction in the run with the recorder (from its truth stream)."""
    rows, release = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for record in (True, False):
            res = _stack_run(seconds, record=record, netem=True, out=Path(tmp) / f"rec{int(record)}")
            for direction, entry in res["metrics"].get("packets", {}).items() if record else ():
                for part, key in (("whole run", "lateness_us"), ("while sending", "lateness_us_while_sending")):
                    late = entry.get("truth", {}).get(key, {})
                    release.append(
                        {
                            "direction": direction,
                            "part": part,
                            "n": late.get("n"),
                            "p50_us": late.get("p50"),
                            "p99_us": late.get("p99"),
                            "max_us": late.get("max"),
                        }
                    )
            for role in ("master", "slave"):
                loop = res[role]["loop"]
                rows.append(
                    {
                        "case": "netem + recorder" if record else "netem, no recorder",
                        "role": role,
                        "scheduling": res[role].get("scheduling", ""),
                        **{
                            k: loop[k]
                            for k in (
                                "ticks",
                                "lateness_us_p50",
                                "lateness_us_p99",
                                "lateness_us_max",
                                "late_share",
                                "missed_share",
                                "body_us_p50",
                                "body_us_p99",
                            )
                        },
                    }
                )
    return rows, release


def one_way_latency(seconds: float = 10.0) -> list[dict]:
    """Stack (master → slave, direct) vs raw Zenoh, same payload and rate, measured in one run."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "direct"
        _stack_run(seconds, record=True, netem=False, out=out)
        from wavetele.recording.reader import Recording

        rec = Recording(out / "run.mcap")
        delay = rec.array("state/slave", "tau_ts")
        fresh = rec.array("state/slave", "rx_n") > 0
        stack_us = delay[fresh] * 1e6
    raw_us = raw_zenoh_latency(seconds)
    rows = []
    for name, v in (
        ("through the stack (station → Zenoh → station loop)", stack_us),
        ("raw Zenoh pub/sub, same payload", raw_us),
    ):
        rows.append(
            {
                "path": name,
                "n": int(v.size),
                "p50_us": float(np.percentile(v, 50)),
                "p99_us": float(np.percentile(v, 99)),
                "max_us": float(v.max()),
            }
        )
    rows[0]["ratio_p50"] = rows[0]["p50_us"] / rows[1]["p50_us"]
    rows[0]["ratio_p99"] = rows[0]["p99_us"] / rows[1]["p99_us"]
    return rows


def raw_zenoh_latency(seconds: float) -> np.ndarray:
    """Two processes: a paced 1 kHz publisher of a 133-byte wave packet, a subscriber timing arrivals."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        result = Path(tmp) / "lat.json"
        sub = subprocess.Popen([sys.executable, "-m", "wavetele.bench.stack", "sub", str(port), str(seconds + 3), str(result)])
        try:
            time.sleep(0.5)  # the subscriber listens; the publisher's connect retries anyway
            subprocess.run(
                [sys.executable, "-m", "wavetele.bench.stack", "pub", str(port), str(seconds)], check=True, timeout=seconds + 30
            )
            sub.wait(timeout=seconds + 30)
        finally:
            if sub.poll() is None:
                sub.kill()
        return np.array(json.loads(result.read_text()))


def _conf(port: int, listen: bool):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    key = "listen/endpoints" if listen else "connect/endpoints"
    c.insert_json5(key, json.dumps([f"tcp/127.0.0.1:{port}"]))
    return c


def _publisher(port: int, seconds: float) -> None:
    import zenoh

    from wavetele.common.packets import WavePacket, encode
    from wavetele.kit.pacing import Pacer, SystemClock
    from wavetele.kit.zenoh_session import declare_wave_publisher

    with zenoh.open(_conf(port, False)) as s:
        pub = declare_wave_publisher(s, "bench/latency")
        time.sleep(1.0)
        clock = SystemClock()

        def body(k: int, now: int) -> None:
            pub.put(encode(WavePacket("bench", 0, 1, k, k, time.time_ns(), 0.1, 0.2, 1.0, 2.0, 3.0, 0)))

        Pacer(1_000_000, clock).run(clock.now_ns(), body, n_ticks=round(seconds * 1000))


def _subscriber(port: int, seconds: float, out: str) -> None:
    import msgpack
    import zenoh

    lat: list[float] = []
    with zenoh.open(_conf(port, True)) as s:

        def cb(sample: zenoh.Sample) -> None:
            t = time.time_ns()
            lat.append((t - msgpack.unpackb(sample.payload.to_bytes())["t"]) / 1e3)

        sub = s.declare_subscriber("bench/latency", cb)
        time.sleep(seconds)
        sub.undeclare()
    Path(out).write_text(json.dumps(lat[100:]))  # the first packets include connection set-up


if __name__ == "__main__":
    if sys.argv[1] == "pub":
        _publisher(int(sys.argv[2]), float(sys.argv[3]))
    else:
        _subscriber(int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
