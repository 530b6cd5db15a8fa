"""Pure parts of the proxy: histogram, partial updates, admission reproducibility, scheduler, command line."""

from __future__ import annotations

import argparse
import math
import threading
import time

import msgpack
import numpy as np
import pytest
from wavetele.common.config import ConfigError, load, to_dict
from wavetele.common.histogram import Histogram
from wavetele.common.keys import SessionKeys
from wavetele.common.network import LinkModel, NetworkConfig
from wavetele.common.packets import M2S, S2M, WavePacket, encode
from wavetele.netem.control import apply_update, merge
from wavetele.netem.core import Netem, Pair, payload_seq
from wavetele.netem.proxy import default_pairs, proxy_config
from wavetele.netem.proxy_args import register
from wavetele.netem.scheduler import ReleaseScheduler, WallClock

pytestmark = pytest.mark.timeout(30)

FWD = Pair("forward", "a/sent", "a/recv")
BWD = Pair("backward", "b/sent", "b/recv")
EPOCH = 1_700_000_000_000_000_000

JITTERY = load(
    NetworkConfig,
    {
        "seed": 5,
        "forward": {
            "delay": {"kind": "sine", "mean_s": 0.1, "amplitude_s": 0.05, "period_s": 1.0},
            "jitter": {"kind": "normal", "jitter_s": 0.01, "correlation": 0.5},
            "loss": {"kind": "gilbert-elliott", "p": 0.05, "r": 0.3},
            "duplicate": 0.05,
            "ordering": "free",
        },
        "backward": {"delay": {"kind": "constant", "value_s": 0.02}, "loss": {"kind": "bernoulli", "p": 0.1}},
    },
)


# --- histogram ---------------------------------------------------------------------------------


def test_histogram_percentiles_within_a_thousandth_and_exact_max():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.exponential(50e6, 20_000), rng.integers(0, 1024, 1000)]).astype(np.int64)
    h = Histogram()
    for v in values:
        h.add(int(v))
    p50, p99 = h.percentiles((50, 99))
    np.testing.assert_allclose([p50, p99], np.percentile(values, [50, 99]), rtol=1e-3)
    assert h.max == values.max()
    assert h.count == values.size


def test_histogram_exact_below_1024_empty_is_nan_negative_is_zero():
    h = Histogram()
    assert all(math.isnan(x) for x in h.summary(1.0).values())
    for v in (-5, 3, 3, 7):
        h.add(v)
    assert h.percentiles((25, 50, 100)) == [0.0, 3.0, 7.0]
    assert h.summary(1e-3)["max"] == pytest.approx(0.007)


# --- partial updates ---------------------------------------------------------------------------


def test_merge_is_deep_a_new_kind_replaces_and_null_removes():
    base = {"seed": 1, "forward": {"delay": {"kind": "sine", "mean_s": 1.0, "period_s": 2.0}, "jitter": {"kind": "normal"}}}
    assert merge(base, {"forward": {"delay": {"period_s": 4.0}}})["forward"]["delay"] == {
        "kind": "sine",
        "mean_s": 1.0,
        "period_s": 4.0,
    }
    assert merge(base, {"forward": {"delay": {"kind": "constant", "value_s": 0.2}}})["forward"]["delay"] == {
        "kind": "constant",
        "value_s": 0.2,
    }
    assert "jitter" not in merge(base, {"forward": {"jitter": None}})["forward"]
    assert base["forward"]["delay"]["period_s"] == 2.0  # the base is not touched


def test_apply_update_keeps_everything_it_does_not_name():
    new = apply_update(JITTERY, '{"backward": {"loss": {"kind": "bernoulli", "p": 0.3}}}')
    assert new.backward.loss.p == 0.3
    assert new.forward == JITTERY.forward
    assert (new.seed, new.backward.delay) == (JITTERY.seed, JITTERY.backward.delay)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{nope", "not valid JSON"),
        ("[1, 2]", "expected a JSON object"),
        ('{"forward": {"loss": {"kind": "bernoulli", "p": 1.5}}}', r"forward\.loss\.p: 1\.5 is out of range"),
        ('{"forward": {"delay": {"kind": "warp"}}}', r"forward\.delay\.kind: 'warp' is not allowed"),
        ('{"sideways": {}}', "sideways: unknown key"),
        ('{"seed": 9}', "seed: cannot change while the proxy runs"),
    ],
)
def test_apply_update_refuses_bad_updates_with_the_reason(text, message):
    with pytest.raises(ConfigError, match=message):
        apply_update(JITTERY, text)


# --- admission ---------------------------------------------------------------------------------


def drive(
    net: NetworkConfig, arrivals_ns, payloads, *, max_bytes: int = 65536, reconfigure_at: tuple | None = None
) -> list[dict]:
    """Feed packets through the proxy's admission path; every truth record, releasing in due order."""
    records: list[dict] = []
    pending: list = []
    netem = Netem(
        net,
        epoch_ns=EPOCH,
        schedule=lambda due, c: pending.append((due, c)),
        truth=lambda r: records.append(r._asdict()),
        max_bytes=max_bytes,
    )
    for i, (t, payload) in enumerate(zip(arrivals_ns, payloads, strict=True)):
        if reconfigure_at and i == reconfigure_at[0]:
            netem.reconfigure(reconfigure_at[1])
        netem.arrive(FWD if i % 2 == 0 else BWD, "k", payload, t)
    for due, c in sorted(pending, key=lambda x: x[0]):
        netem.released(c, due)
    return records


def packets(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    arrivals = EPOCH + np.cumsum(rng.integers(200_000, 800_000, n))
    return [int(t) for t in arrivals], [msgpack.packb({"seq": i // 2, "t": 0}) for i in range(n)]


def fates(records: list[dict]) -> list[tuple]:
    return sorted((r["dir"], r["n"], r["copy"], r["fate"], repr(r["planned_delay_s"]), r["due_ns"]) for r in records)


def test_same_seed_and_arrivals_give_the_same_fates_and_due_times():
    arrivals, payloads = packets(4000)
    a, b = drive(JITTERY, arrivals, payloads), drive(JITTERY, arrivals, payloads)
    assert fates(a) == fates(b)
    assert {r["fate"] for r in a} >= {"delivered", "loss"}
    assert any(r["copy"] == 1 for r in a)
    other = drive(load(NetworkConfig, {**to_dict(JITTERY), "seed": 6}), arrivals, payloads)
    assert fates(other) != fates(a)


def test_admission_matches_the_bare_link_model_on_the_wall_clock():
    arrivals, payloads = packets(2000)
    records = drive(JITTERY, arrivals, payloads)
    model = LinkModel(JITTERY.forward, seed=JITTERY.seed, direction="forward")
    expected = []
    for n, t in enumerate(arrivals[0::2]):
        for d in model.admit((t - EPOCH) / 1e9, len(payloads[0])):
            due = None if math.isnan(d.due_s) else EPOCH + round(d.due_s * 1e9)
            expected.append(("forward", n, d.copy, d.fate, repr(d.planned_delay_s), due))
    assert [f for f in fates(records) if f[0] == "forward"] == sorted(expected)
    delivered = [r for r in records if r["fate"] == "delivered"]
    assert all(r["release_ns"] - r["arrival_ns"] == r["due_ns"] - r["arrival_ns"] for r in delivered)


def test_too_large_payloads_skip_the_model_so_other_fates_do_not_shift():
    arrivals, payloads = packets(400)
    payloads[10] = b"x" * 2000  # the forward packet n = 5
    records = {(r["dir"], r["n"]): r for r in drive(JITTERY, arrivals, payloads, max_bytes=1000) if r["copy"] == 0}
    assert records[("forward", 5)]["fate"] == "too-large"
    assert records[("forward", 5)]["seq"] == 5  # no seq read from a refused payload: the counter
    model = LinkModel(JITTERY.forward, seed=JITTERY.seed, direction="forward")
    expected = {n: model.admit((t - EPOCH) / 1e9, len(payloads[0]))[0].fate for n, t in enumerate(arrivals[0::2]) if n != 5}
    assert {n: records[("forward", n)]["fate"] for n in expected} == expected


def test_reconfigure_is_the_models_reconfigure_at_the_same_packet():
    arrivals, payloads = packets(2000)
    faster = apply_update(
        JITTERY, '{"forward": {"delay": {"kind": "constant", "value_s": 0.01}}, "backward": {"loss": {"kind": "none"}}}'
    )
    a = drive(JITTERY, arrivals, payloads, reconfigure_at=(1000, faster))
    b = drive(JITTERY, arrivals, payloads, reconfigure_at=(1000, faster))
    assert fates(a) == fates(b)
    late_bwd = [r for r in a if r["dir"] == "backward" and r["n"] >= 500]
    assert {r["fate"] for r in late_bwd} == {"delivered"}
    with pytest.raises(ValueError, match="seed"):
        Netem(JITTERY, epoch_ns=EPOCH, schedule=lambda *a: None, truth=lambda r: None).reconfigure(NetworkConfig(seed=1))


def test_payload_seq_reads_only_an_integer_seq_of_a_map():
    assert payload_seq(msgpack.packb({"seq": 42, "w": [1.0]})) == 42
    for payload in (b"", b"\xc1", msgpack.packb([1]), msgpack.packb({"seq": 1.0}), msgpack.packb({"seq": True}), b"\x81"):
        assert payload_seq(payload) is None


def test_wave_packets_seq_comes_from_their_fixed_layout_as_from_a_decode():
    """netem reads a wave packet's seq from its fixed bytes (no msgpack decode): the number a decode gives;
    another session's packet, or one in the other direction's layout, is decoded instead."""
    copies: list = []
    netem = Netem(NetworkConfig(seed=1), epoch_ns=EPOCH, schedule=lambda due, c: copies.append(c), truth=print, session="s1")
    cases = [(FWD, M2S, "s1"), (BWD, S2M, "s1"), (FWD, M2S, "other"), (BWD, M2S, "s1")]
    for i, (pair, code, session) in enumerate(cases):
        netem.arrive(pair, "k", encode(WavePacket(session, code, 9, 1000 + i, i, EPOCH + i, 0.5, 0.5)), EPOCH + i * 10**6)
    assert [c.seq for c in copies] == [1000, 1001, 1002, 1003]


def test_min_lead_follows_the_shortest_due_minus_arrival_of_the_recent_copies():
    """The proxy looks for arrivals every half of this lead: it must see a delay drop within two windows."""
    from wavetele.netem.core import LEAD_WINDOW

    def net(delay_s: float) -> NetworkConfig:
        return load(NetworkConfig, {"seed": 1, "forward": {"delay": {"kind": "constant", "value_s": delay_s}}})

    netem = Netem(net(0.5), epoch_ns=EPOCH, schedule=lambda due, c: None, truth=lambda r: None)
    assert netem.min_lead_ns() is None
    t = EPOCH
    for _ in range(10):
        t += 10**6
        netem.arrive(FWD, "k", b"x", t)
    assert netem.min_lead_ns() == 500_000_000
    netem.reconfigure(net(0.004))
    t += 10**9  # past the copies in flight, which a FIFO link would not let it overtake
    netem.arrive(FWD, "k", b"x", t)
    assert netem.min_lead_ns() == 4_000_000
    netem.reconfigure(net(0.5))
    for i in range(2 * LEAD_WINDOW):
        netem.arrive(FWD, "k", b"x", t + (1 + i) * 10**6)
    assert netem.min_lead_ns() == 500_000_000  # the short lead has aged out


# --- scheduler ---------------------------------------------------------------------------------


def test_scheduler_releases_in_due_order_never_early_even_when_an_earlier_item_comes_later():
    clock = WallClock()
    out: list[tuple[int, int]] = []
    done = threading.Event()

    def release(batch):
        t = clock.now_ns()
        out.extend((due, t) for due in batch)
        if len(out) == 4:
            done.set()

    s = ReleaseScheduler(release, clock.now_ns, spin_ns=200_000)
    s.start()
    t0 = clock.now_ns()
    for offset_ms in (300, 100, 200):
        s.push(t0 + offset_ms * 1_000_000, t0 + offset_ms * 1_000_000)
    time.sleep(0.05)
    s.push(t0 + 60_000_000, t0 + 60_000_000)  # earlier than everything waiting: wakes the thread
    assert done.wait(5.0)
    assert [due for due, _ in out] == sorted(due for due, _ in out)
    assert all(t >= due for due, t in out)
    assert all(t - due < 50_000_000 for due, t in out)  # loose: precision is the benchmark's business
    assert s.stop() == []


def test_scheduler_stop_returns_what_is_left_or_drains_it():
    clock = WallClock()
    released: list[int] = []
    s = ReleaseScheduler(released.extend, clock.now_ns)
    s.start()
    t0 = clock.now_ns()
    for k in range(5):
        s.push(t0 + (10 + k) * 1_000_000_000, k)
    assert s.stop() == [0, 1, 2, 3, 4]
    assert released == []

    d = ReleaseScheduler(released.extend, clock.now_ns)
    d.start()
    t0 = clock.now_ns()
    for k in range(5):
        d.push(t0 + (50 + 10 * k) * 1_000_000, k)
    assert d.stop(drain=True) == []
    assert released == [0, 1, 2, 3, 4]
    assert clock.now_ns() >= t0 + 90_000_000


def test_scheduler_failure_is_kept_and_visible():
    clock = WallClock()

    def release(batch):
        raise RuntimeError("broken transport")

    s = ReleaseScheduler(release, clock.now_ns)
    s.start()
    s.push(clock.now_ns(), 0)
    wait = time.monotonic() + 5
    while s.running and time.monotonic() < wait:
        time.sleep(0.01)
    assert not s.running
    assert isinstance(s.failure, RuntimeError)


def test_wall_clock_reads_like_time_ns():
    assert abs(WallClock().now_ns() - time.time_ns()) < 5_000_000


# --- command line ------------------------------------------------------------------------------


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["netem", *argv])


def test_pairs_default_and_custom():
    assert proxy_config(parse("--session", "s1")).pairs == default_pairs(SessionKeys("s1"))
    cfg = proxy_config(parse("--pair", "forward:lab/a/out/**=lab/b/in", "--pair", "backward:lab/b/out=lab/a/in"))
    assert cfg.pairs == (Pair("forward", "lab/a/out/**", "lab/b/in"), Pair("backward", "lab/b/out", "lab/a/in"))
    assert cfg.network == NetworkConfig()


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("forward:a=", "expected DIR:FROM=TO"),
        ("sideways:a=b", "direction 'sideways' is not allowed"),
        ("forward:a//b=c", "FROM 'a//b' is not a key expression"),
        ("forward:a=b/*", "must be a plain key"),
        ("forward:a/*=a/b", "it would re-send its own output"),
        ("forward:wavetele/default/**=x/y", "which the proxy publishes"),
    ],
)
def test_bad_pairs_are_refused(spec, message):
    with pytest.raises(ConfigError, match=message):
        proxy_config(parse("--pair", spec))


def test_network_from_scenario_config_and_seed(tmp_path):
    scenario = tmp_path / "sc.toml"
    scenario.write_text('[run]\nseed = 7\n[network.forward.delay]\nkind = "constant"\nvalue_s = 0.3\n', encoding="utf-8")
    net = proxy_config(parse("--scenario", str(scenario))).network
    assert (net.seed, net.forward.delay.value_s) == (7, 0.3)  # as the simulator: run.seed when [network] has none
    config = tmp_path / "net.toml"
    config.write_text('seed = 3\n[backward.loss]\nkind = "bernoulli"\np = 0.1\n', encoding="utf-8")
    net = proxy_config(parse("--config", str(config), "--seed", "4")).network
    assert (net.seed, net.backward.loss.p) == (4, 0.1)
    config.write_text("[forward]\nloss = 3\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"forward\.loss"):
        proxy_config(parse("--config", str(config)))
