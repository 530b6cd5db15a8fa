"""The real proxy process on 127.0.0.1: delays, loss, delivery, control, bad input and shutdown."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest
from e2e.procs import probe_beside
from proxy.conftest import READY_TIMEOUT_S, Proxy, wait_for
from wavetele.common.config import ConfigError, load, to_dict
from wavetele.common.network import LinkModel, NetworkConfig
from wavetele.netem.control import get_config, set_config

pytestmark = pytest.mark.integration

NET = load(
    NetworkConfig,
    {
        "seed": 11,
        "forward": {"delay": {"kind": "constant", "value_s": 0.05}},
        "backward": {"delay": {"kind": "constant", "value_s": 0.02}, "loss": {"kind": "bernoulli", "p": 0.2}},
    },
)


def send(proxy: Proxy, n: int, *, rate_hz: float = 1000.0, directions: tuple[str, ...] = ("m2s", "s2m")) -> dict:
    """Publish ``n`` msgpack packets per direction, paced at about ``rate_hz``; returns {(dir, seq): payload}."""
    pubs = {d: proxy.publisher(proxy.keys.sent(d)) for d in directions}
    sent = {}
    t0 = time.monotonic()
    for k in range(n):
        while time.monotonic() < t0 + k / rate_hz:
            time.sleep(0.0002)
        for d, pub in pubs.items():
            payload = msgpack.packb({"seq": k, "t": time.time_ns(), "w": [0.5 * k]})
            pub.put(payload)
            sent[(d, k)] = payload
    return sent


def settle(proxy: Proxy, count: int) -> None:
    wait_for(lambda: len(proxy.got.truth) >= count, 10.0, f"{count} truth records")


def quiesce(proxy: Proxy) -> dict:
    """Wait for a state published after now with nothing in flight and a truth record for every copy admitted."""
    after = time.time_ns()

    def quiet() -> bool:
        if not proxy.got.states or proxy.got.states[-1]["t_ns"] < after:
            return False
        dirs = proxy.got.states[-1]["directions"].values()
        admitted = sum(sum(d["fates"].values()) for d in dirs)
        return all(d["in_flight"] == 0 for d in dirs) and len(proxy.got.truth) >= admitted

    wait_for(quiet, 10.0, "the proxy to finish every packet")
    return proxy.got.states[-1]


@pytest.mark.timeout(90)
def test_delays_loss_and_delivery_through_real_zenoh(start_proxy, tmp_path):
    proxy = start_proxy(NET)
    n = 600
    # the probe's window is the releases' (the sends and the longest delay): a stall of the host makes as many late
    # releases a direction as late probe ticks, so their p99s compare like with like
    with probe_beside(n / 1000 + 0.1, tmp_path / "probe.json", start_in_s=1.0) as probe:
        time.sleep(max(0.0, (probe["start_at_ns"] - time.time_ns()) / 1e9))
        sent = send(proxy, n)
    state = quiesce(proxy)
    fwd, bwd = proxy.got.truth_of("forward"), proxy.got.truth_of("backward")
    assert len(fwd) == state["directions"]["forward"]["packets"] > 0.97 * n  # Zenoh's DROP may lose a few on the way in
    assert len(bwd) == state["directions"]["backward"]["packets"] > 0.97 * n
    assert state["foreign_stamps"] == 0  # every arrival time is Zenoh's ingress stamp, not when netem got to it

    for rows, planned in ((fwd, 0.05), (bwd, 0.02)):
        delivered = [r for r in rows if r["fate"] == "delivered"]
        applied = np.array([(r["release_ns"] - r["arrival_ns"]) / 1e9 for r in delivered])
        assert all(r["planned_delay_s"] == planned for r in delivered)
        assert all(r["release_ns"] >= r["due_ns"] for r in delivered)  # never early
        assert all(r["lateness_ns"] == r["release_ns"] - r["due_ns"] for r in delivered)
        # the model, to the ns: due = arrival + delay, held behind the previous due (fifo) where stamps come out of order
        lead_ns = np.array([r["due_ns"] - r["arrival_ns"] for r in delivered]) - planned * 1e9
        assert np.all(lead_ns >= -1) and abs(np.median(lead_ns)) <= 1, np.percentile(lead_ns, [0, 50, 100])
        # the release against a bare loop beside it, never absolutely: on this kind of host a loop alone is 1-2 ms late
        # at the median on a bad day (CI saw netem's median 1.2 ms late). Quiet, the median is tens of µs; the tail
        # within 3× the probe's (2.6× seen with two CPU hogs beside the test; precision: wavetele.bench.netem)
        late_us = np.array([(r["release_ns"] - r["due_ns"]) / 1e3 for r in delivered])
        assert np.median(late_us) <= max(2 * probe["lateness_us_p50"], 500.0), (np.median(late_us), probe)
        assert np.percentile(late_us, 99) <= max(3 * probe["lateness_us_p99"], 500.0), (np.percentile(late_us, 99), probe)
        assert np.median(applied) >= planned

    # loss p = 0.2: exactly the packets an offline model with the same seed loses, by arrival index
    model = LinkModel(NET.backward, seed=NET.seed, direction="backward")
    offline_lost = {i for i in range(len(bwd)) if model.admit(i / 1000, 30)[0].fate == "loss"}
    assert {r["n"] for r in bwd if r["fate"] == "loss"} == offline_lost
    assert 0.15 < len(offline_lost) / len(bwd) < 0.25
    assert {r["fate"] for r in fwd} == {"delivered"}

    # what is delivered really arrives on the recv keys, byte for byte, one delay after it was sent
    wait_for(lambda: len(proxy.got.recv) >= sum(r["fate"] == "delivered" for r in fwd + bwd), 5.0, "the delivered packets")
    by_dir = {"m2s": [], "s2m": []}
    for key, payload, t_ns in proxy.got.recv:
        d = key.split("/")[-2]
        p = msgpack.unpackb(payload)
        assert sent[(d, p["seq"])] == payload
        by_dir[d].append((p["seq"], (t_ns - p["t"]) / 1e9))
    assert sorted(s for s, _ in by_dir["s2m"]) == sorted(r["seq"] for r in bwd if r["fate"] == "delivered")
    # (this process's own callbacks add their wake-up: 2 ms, and the probe's median lateness twice over)
    slack = 2e-3 + 2 * probe["lateness_us_p50"] / 1e6
    for d, planned in (("m2s", 0.05), ("s2m", 0.02)):
        assert planned <= np.median([x for _, x in by_dir[d]]) <= planned + slack, (d, slack)

    code, out, _ = proxy.stop()
    assert code == 0
    assert "netem summary" in out


@pytest.mark.timeout(60)
def test_runtime_control_get_partial_update_and_refusal(start_proxy):
    proxy = start_proxy(NET)
    key = proxy.keys.netem_control
    assert get_config(proxy.session, key) == to_dict(NET)

    new = set_config(proxy.session, key, {"forward": {"delay": {"kind": "constant", "value_s": 0.2}}})
    expected = to_dict(NET)
    expected["forward"]["delay"] = {"kind": "constant", "value_s": 0.2}
    assert new == expected
    assert get_config(proxy.session, key) == expected  # backward, seed and the rest unchanged

    with pytest.raises(ConfigError, match=r"backward\.loss\.p.*out of range"):
        set_config(proxy.session, key, {"backward": {"loss": {"kind": "bernoulli", "p": 2.0}}})
    with pytest.raises(ConfigError, match="not valid JSON"):
        set_config(proxy.session, key, "{forward")
    assert get_config(proxy.session, key) == expected

    # the new delay applies to packets admitted from now on; the meta record follows the change
    send(proxy, 50, directions=("m2s",))
    settle(proxy, 50)
    assert {r["planned_delay_s"] for r in proxy.got.truth_of("forward")} == {0.2}
    wanted = load(NetworkConfig, expected).config_hash()
    wait_for(lambda: any(m["config_hash"] == wanted for m in proxy.got.meta), 5.0, "meta with the new config hash")

    # the command-line client talks to the same queryable
    argv = [
        sys.executable,
        "-m",
        "wavetele.cli",
        "netem",
        "--session",
        proxy.keys.session,
        "--connect",
        proxy.endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
    ]
    got = subprocess.run([*argv, "--get-config"], capture_output=True, text=True, timeout=READY_TIMEOUT_S)
    assert got.returncode == 0, got.stderr
    assert json.loads(got.stdout) == expected
    bad = subprocess.run(
        [*argv, "--set", '{"forward": {"duplicate": -1}}'], capture_output=True, text=True, timeout=READY_TIMEOUT_S
    )
    assert bad.returncode == 2
    assert "forward.duplicate" in bad.stderr
    assert proxy.stop()[0] == 0


@pytest.mark.timeout(60)
def test_bad_input_is_dropped_and_counted(start_proxy):
    proxy = start_proxy(NET, "--max-bytes", "1000")
    pub = proxy.publisher(proxy.keys.sent("m2s"))
    for payload in (b"\xc1 not msgpack", b"", b"x" * 5000, msgpack.packb([1, 2, 3]), msgpack.packb({"seq": "no"})):
        pub.put(payload)
    settle(proxy, 5)
    rows = sorted(proxy.got.truth_of("forward"), key=lambda r: r["n"])
    assert [r["fate"] for r in rows] == ["delivered", "delivered", "too-large", "delivered", "delivered"]
    assert [r["seq"] for r in rows] == [0, 1, 2, 3, 4]  # no usable seq in the payload: the proxy's counter
    assert rows[2]["size"] == 5000
    assert proxy.stop()[0] == 0
    assert proxy.got.states[-1]["errors"] == 0
    assert proxy.got.states[-1]["directions"]["forward"]["fates"]["too-large"] == 1


@pytest.mark.timeout(60)
def test_sigint_drops_in_flight_prints_summary_and_closes(start_proxy):
    slow = load(NetworkConfig, {"seed": 1, "forward": {"delay": {"kind": "constant", "value_s": 5.0}}})
    proxy = start_proxy(slow)
    send(proxy, 20, directions=("m2s",))
    wait_for(lambda: proxy.got.states and proxy.got.states[-1]["directions"]["forward"]["packets"] == 20, 5.0, "20 admitted")
    t0 = time.monotonic()
    code, out, _ = proxy.stop()
    assert code == 0
    assert time.monotonic() - t0 < 5.0  # did not wait for the 5 s delay
    assert "netem summary" in out
    assert "forward" in out and "shutdown" in out
    wait_for(proxy.got.gone.is_set, 5.0, "the liveliness token to go")  # the session was closed
    assert [r["fate"] for r in proxy.got.truth_of("forward")] == ["shutdown"] * 20
    assert proxy.got.states[-1]["directions"]["forward"]["fates"]["shutdown"] == 20
    assert not proxy.got.recv


@pytest.mark.timeout(60)
def test_drain_releases_in_flight_packets_before_exit(start_proxy):
    net = load(NetworkConfig, {"seed": 1, "forward": {"delay": {"kind": "constant", "value_s": 0.5}}})
    proxy = start_proxy(net, "--drain")
    send(proxy, 20, directions=("m2s",))
    wait_for(lambda: proxy.got.states and proxy.got.states[-1]["directions"]["forward"]["packets"] == 20, 5.0, "20 admitted")
    code, out, _ = proxy.stop()
    assert code == 0
    assert "drained" in out
    wait_for(lambda: len(proxy.got.recv) == 20, 5.0, "the drained packets")
    assert [r["fate"] for r in proxy.got.truth_of("forward")] == ["delivered"] * 20
