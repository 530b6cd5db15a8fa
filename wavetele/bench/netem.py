"""Release precision of the real proxy, for the project's ``bench`` command (not for tests).

As in a run: ``wavetele netem`` is a subprocess, a paced publisher in a process of its own
sends both directions at ``rate_hz``, and this process listens to the truth stream and the recv
keys. Lateness is release − due from the truth records (the proxy's own clock); delivery
lateness adds the Zenoh hop to this process. Nothing is printed: the caller gets a dict.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh

from wavetele.common.config import load, to_dict
from wavetele.common.keys import SessionKeys
from wavetele.common.network import LinkConfig, NetworkConfig
from wavetele.common.network.bench import admit_cost_us
from wavetele.kit.pacing import Pacer, SystemClock
from wavetele.kit.tomlout import dumps

__all__ = ["release_lateness"]

READY_TIMEOUT_S = 20.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _conf(listen: list[str], connect: list[str]) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    return conf


def _publish(session_name: str, connect: str, rate_hz: float, seconds: float, size_bytes: int) -> dict[str, Any]:
    """The paced publisher (run as its own process, so its pacing does not share a GIL with the collector)."""
    keys = SessionKeys(session_name)
    with zenoh.open(_conf(["tcp/127.0.0.1:0"], [connect])) as session:
        pubs = [
            session.declare_publisher(
                keys.sent(d), priority=zenoh.Priority.REAL_TIME, congestion_control=zenoh.CongestionControl.DROP
            )
            for d in ("m2s", "s2m")
        ]
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not all(p.matching_status.matching for p in pubs) and time.monotonic() < deadline:
            time.sleep(0.01)
        pad = b"\0" * max(0, size_bytes - 40)

        def body(k: int, now_ns: int) -> None:
            for p in pubs:
                p.put(msgpack.packb({"seq": k, "t": now_ns, "pad": pad}))

        pacer = Pacer(round(1e9 / rate_hz), SystemClock())
        pacer.run(time.time_ns() + 50_000_000, body, n_ticks=round(seconds * rate_hz))
        return pacer.stats.summary()


def _percentiles(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    if not a.size:
        return {"p50": float("nan"), "p99": float("nan"), "p999": float("nan"), "max": float("nan")}
    p50, p99, p999 = np.percentile(a, [50, 99, 99.9])
    return {"p50": float(p50), "p99": float(p99), "p999": float(p999), "max": float(a.max())}


def release_lateness(
    rate_hz: float = 1000.0,
    seconds: float = 10.0,
    *,
    delay_s: float = 0.05,
    link: dict | None = None,
    cpu_load: int = 0,
    size_bytes: int = 133,
    proxy_args: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Run a proxy (both directions: ``link`` as a LinkConfig dict, default a constant ``delay_s``) at
    ``rate_hz`` per direction for ``seconds``, with ``cpu_load`` busy processes beside it.

    Returns, per direction, release lateness (µs: p50, p99, p999, max), delivery lateness (µs, due →
    received here), the applied-minus-planned delay (µs), counts, and the model cost per packet
    (µs, inside the proxy and offline), plus the publisher's own pacing and the proxy's CPU share
    (CPU seconds per second, from readiness to the end of the traffic).
    """
    link_cfg = load(LinkConfig, link or {"delay": {"kind": "constant", "value_s": delay_s}}, source="link")
    net = NetworkConfig(seed=1, forward=link_cfg, backward=link_cfg)
    name = f"bench-{secrets.token_hex(4)}"
    keys = SessionKeys(name)
    proxy_port, own_port = _free_port(), _free_port()
    proxy_ep, own_ep = f"tcp/127.0.0.1:{proxy_port}", f"tcp/127.0.0.1:{own_port}"
    truth: list[dict] = []
    received: list[tuple[str, bytes, int]] = []
    states: list[dict] = []
    alive = threading.Event()
    with tempfile.TemporaryDirectory() as tmp:
        cfg_path = Path(tmp) / "network.toml"
        cfg_path.write_text(dumps(to_dict(net)), encoding="utf-8")
        log = open(Path(tmp) / "netem.log", "w+b")  # noqa: SIM115 — read back on failure
        argv = [
            sys.executable,
            "-m",
            "wavetele.cli",
            "netem",
            "--config",
            str(cfg_path),
            "--session",
            name,
            "--listen",
            proxy_ep,
            "--connect",
            own_ep,
            *proxy_args,
        ]
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        helpers: list[subprocess.Popen] = []
        try:
            with zenoh.open(_conf([own_ep], [proxy_ep])) as session:
                subs = [
                    session.liveliness().declare_subscriber(keys.alive("netem"), lambda s: alive.set(), history=True),
                    session.declare_subscriber(keys.truth, lambda s: truth.append(msgpack.unpackb(s.payload.to_bytes()))),
                    session.declare_subscriber(keys.netem_state, lambda s: states.append(msgpack.unpackb(s.payload.to_bytes()))),
                    *(
                        session.declare_subscriber(
                            keys.recv(d), lambda s, d=d: received.append((d, s.payload.to_bytes(), time.time_ns()))
                        )
                        for d in ("m2s", "s2m")
                    ),
                ]
                if not alive.wait(READY_TIMEOUT_S):
                    raise RuntimeError(f"netem did not come up: {_log_text(log)}")
                cpu0, wall0 = _cpu_seconds(proc.pid), time.monotonic()
                helpers += [
                    subprocess.Popen(
                        [sys.executable, "-c", "while True: pass"],
                        start_new_session=True,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                    for _ in range(cpu_load)
                ]
                pub_args = json.dumps([name, proxy_ep, rate_hz, seconds, size_bytes])
                pub = subprocess.Popen(
                    [sys.executable, "-m", "wavetele.bench.netem", pub_args],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    start_new_session=True,
                )
                helpers.append(pub)
                out, err = pub.communicate(timeout=seconds + READY_TIMEOUT_S + 10)
                if pub.returncode != 0:
                    raise RuntimeError(f"the bench publisher failed: {err.decode('utf-8', 'replace')[-2000:]}")
                pacing = json.loads(out)
                expected = 2 * round(seconds * rate_hz)
                settle = time.monotonic() + net.forward.max_delay_s() + 2.0
                while len(truth) < expected and time.monotonic() < settle:
                    time.sleep(0.05)
                n_states = len(states)
                while len(states) == n_states and time.monotonic() < settle + 2.0:  # one more state: counters complete
                    time.sleep(0.05)
                cpu_share = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
                for s in subs:
                    s.undeclare()
        finally:
            for h in helpers:
                if h.poll() is None:
                    os.killpg(h.pid, signal.SIGKILL)
                h.wait()
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            log.close()
    return _result(
        net,
        truth,
        received,
        states,
        pacing,
        rate_hz=rate_hz,
        seconds=seconds,
        cpu_load=cpu_load,
        proxy_args=proxy_args,
        exit_code=proc.returncode,
        proxy_cpu_share=cpu_share,
    )


def _cpu_seconds(pid: int) -> float:
    """CPU time (user + system) a process has used so far, from /proc (nan elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _log_text(log: Any) -> str:
    log.flush()
    log.seek(0)
    return log.read().decode("utf-8", "replace")[-2000:]


def _result(
    net: NetworkConfig, truth: list[dict], received: list[tuple[str, bytes, int]], states: list[dict], pacing: dict, **info: Any
) -> dict[str, Any]:
    due = {(r["key"].rsplit("/", 2)[-2], r["seq"]): r["due_ns"] for r in truth if r["fate"] == "delivered"}
    rx: dict[str, list[float]] = {"m2s": [], "s2m": []}
    for k, payload, t in received:
        due_ns = due.get((k, msgpack.unpackb(payload)["seq"]))
        if due_ns is not None:
            rx[k].append((t - due_ns) / 1e3)
    out: dict[str, Any] = {**info, "config": to_dict(net.forward), "pacing": pacing}
    last = states[-1]["directions"] if states else {}
    for direction, k in (("forward", "m2s"), ("backward", "s2m")):
        rows = [r for r in truth if r["dir"] == direction and r["fate"] == "delivered"]
        out[direction] = {
            "released": len(rows),
            "received": len(rx[k]),
            "fates": last.get(direction, {}).get("fates", {}),
            "lateness_us": _percentiles([r["lateness_ns"] / 1e3 for r in rows]),
            "delivery_lateness_us": _percentiles(rx[k]),
            "applied_minus_planned_us": _percentiles(
                [(r["release_ns"] - r["arrival_ns"]) / 1e3 - r["planned_delay_s"] * 1e6 for r in rows]
            ),
            "model_us_in_proxy": last.get(direction, {}).get("model_us", {}),
        }
    out["model_admit_us_offline"] = admit_cost_us(net.forward, n=20_000)
    return out


if __name__ == "__main__":
    print(json.dumps(_publish(*json.loads(sys.argv[1]))))
