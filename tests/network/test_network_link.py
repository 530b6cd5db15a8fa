"""LinkModel: ordering, blackouts, rate and queue limits, duplication, reproducibility, reconfigure."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wavetele.common.delay_profiles import Constant, Fluctuation, PiecewiseLinear, Step, Trace
from wavetele.common.network import (
    Blackouts,
    GilbertElliottLoss,
    LinkConfig,
    LinkModel,
    NormalJitter,
    ParetoJitter,
    UniformJitter,
    blackout_windows,
)
from wavetele.common.network.bench import BENCH_CONFIGS, admit_cost_us

FALL = Step(before_s=6.0, after_s=0.1, at_s=2.0)  # falls 5.9 s at once: far faster than real time


def _delivered_dues(run) -> np.ndarray:
    return np.array([d.due_s for ds in run.decisions for d in ds if d.delivered])


# --- ordering ---------------------------------------------------------------------------


@pytest.mark.parametrize("jitter", [None, NormalJitter(jitter_s=0.02), ParetoJitter(jitter_s=0.02, correlation=0.3)])
def test_fifo_never_reorders(run_link, jitter):
    run = run_link(LinkConfig(delay=FALL, jitter=jitter, duplicate=0.1), 10_000)
    dues = _delivered_dues(run)
    assert len(dues) > 10_000
    assert (np.diff(dues) >= 0).all()


def test_fifo_turns_a_falling_delay_into_a_burst(run_link):
    run = run_link(LinkConfig(delay=FALL), 10_000)
    a, due = run.arrivals, run.due()
    assert (due[a < 2.0] == a[a < 2.0] + 6.0).all()
    waiting = (a >= 2.0) & (a + 0.1 < due[a < 2.0][-1])
    assert (due[waiting] == due[a < 2.0][-1]).all()  # all leave behind the last slow packet, at once
    later = a + 0.1 > 7.999
    assert np.allclose(due[later], a[later] + 0.1, rtol=0, atol=1e-12)


def test_free_lets_packets_after_the_fall_overtake(run_link):
    run = run_link(LinkConfig(delay=FALL, ordering="free"), 10_000)
    a, due = run.arrivals, run.due()
    assert np.allclose(due, a + np.where(a < 2.0, 6.0, 0.1), rtol=0, atol=1e-12)
    last_slow = due[a < 2.0][-1]
    overtaking = (a >= 2.0) & (due < last_slow)
    assert overtaking.sum() == np.sum((a >= 2.0) & (a + 0.1 < last_slow)) > 5000
    assert (np.diff(due) < 0).sum() == 1  # one reordering point, exactly where the profile says


def test_free_with_jitter_reorders(run_link):
    run = run_link(LinkConfig(delay=Constant(value_s=0.1), jitter=UniformJitter(jitter_s=0.005), ordering="free"), 5000)
    assert (np.diff(run.due()) < 0).sum() > 1000


@settings(max_examples=40, deadline=None)
@given(
    points=st.lists(st.tuples(st.floats(0, 3), st.floats(0, 2)), min_size=1, max_size=6),
    gaps=st.lists(st.floats(0, 0.01), min_size=1, max_size=300),
    jitter_s=st.floats(0, 0.05),
    ordering=st.sampled_from(["fifo", "free"]),
    seed=st.integers(0, 2**32),
)
def test_due_times_are_consistent(points, gaps, jitter_s, ordering, seed):
    ts = sorted({round(t, 6) for t, _ in points})
    profile = PiecewiseLinear(points=tuple((t, d) for t, (_, d) in zip(ts, points, strict=False)))
    cfg = LinkConfig(delay=profile, jitter=NormalJitter(jitter_s=jitter_s), ordering=ordering, duplicate=0.2)
    model = LinkModel(cfg, seed=seed, direction="backward")
    arrivals = np.cumsum(gaps)
    decisions = [model.admit(float(a), 100) for a in arrivals]
    last = -math.inf
    for a, ds in zip(arrivals, decisions, strict=True):
        assert [d.copy for d in ds] in ([0], [0, 1])
        for d in ds:
            assert d.fate == "delivered" and d.planned_delay_s >= 0
            if ordering == "free":
                assert d.due_s == a + d.planned_delay_s
            else:
                assert d.due_s >= max(last, a + d.planned_delay_s)
                last = d.due_s


# --- blackouts --------------------------------------------------------------------------

BLACKOUTS = dict(
    windows=((0.5, 0.7), (3.0, 3.25)), period_s=2.0, duration_s=0.1, offset_s=1.0, rate_per_s=0.5, mean_duration_s=0.05
)


def _inside(arrivals: np.ndarray, windows) -> tuple[np.ndarray, np.ndarray]:
    inside = np.zeros(len(arrivals), dtype=bool)
    end = np.full(len(arrivals), np.nan)
    for s, e in windows:
        hit = (arrivals >= s) & (arrivals < e)
        inside |= hit
        end[hit] = e
    return inside, end


def test_blackout_drop_drops_exactly_its_windows(run_link):
    cfg = LinkConfig(delay=Constant(value_s=0.05), blackouts=Blackouts(policy="drop", **BLACKOUTS))
    run = run_link(cfg, 10_000, seed=3)
    windows = blackout_windows(cfg.blackouts, seed=3, direction="forward", until_s=10.0)
    assert len(windows) >= 8
    inside, _ = _inside(run.arrivals, windows)
    fates = run.fates()
    assert (fates[inside] == "blackout").all()
    assert (fates[~inside] == "delivered").all()
    assert np.allclose(run.due()[~inside], run.arrivals[~inside] + 0.05, rtol=0, atol=1e-12)
    assert run.model.stats.fates["blackout"] == inside.sum() > 500


def test_blackout_hold_releases_its_windows_at_once_at_the_end(run_link):
    cfg = LinkConfig(delay=Constant(value_s=0.05), blackouts=Blackouts(policy="hold", **BLACKOUTS))
    run = run_link(cfg, 10_000, seed=3)
    windows = blackout_windows(cfg.blackouts, seed=3, direction="forward", until_s=10.0)
    inside, end = _inside(run.arrivals, windows)
    assert (run.fates() == "delivered").all()
    due = run.due()
    assert (due[inside] == end[inside] + 0.05).all()  # the shock wave: everything held leaves together
    assert np.allclose(due[~inside], run.arrivals[~inside] + 0.05, rtol=0, atol=1e-12)
    assert (np.diff(due) >= 0).all()
    assert run.model.stats.held == inside.sum()


def test_blackout_windows_merge_and_are_reproducible():
    cfg = Blackouts(windows=((1.0, 2.0), (1.5, 3.0), (3.0, 3.5)), period_s=10.0, duration_s=1.0, offset_s=3.2)
    assert blackout_windows(cfg, seed=0, direction="forward", until_s=15) == [(1.0, 4.2), (13.2, 14.2)]
    rnd = Blackouts(rate_per_s=1.0, mean_duration_s=0.1)
    a = blackout_windows(rnd, seed=5, direction="forward", until_s=100)
    assert a == blackout_windows(rnd, seed=5, direction="forward", until_s=100)
    assert a != blackout_windows(rnd, seed=5, direction="backward", until_s=100)
    assert 70 < len(a) < 130


# --- rate and queue -----------------------------------------------------------------------


def test_rate_limit_spaces_packets_by_their_serialisation_time(run_link):
    cfg = LinkConfig(delay=Constant(value_s=0.02), jitter=UniformJitter(jitter_s=0.002), rate_bps=1e6, overhead_bytes=25)
    run = run_link(cfg, 4000, rate_hz=2000.0, size=100)  # offers 2 Mbit/s to a 1 Mbit/s link
    tx = 125 * 8 / 1e6
    dues = _delivered_dues(run)
    assert (np.diff(dues) >= tx - 1e-12).all()
    first = run.decisions[0][0]
    assert first.due_s == pytest.approx(first.planned_delay_s + tx)


def test_queue_limits_count_overflows(run_link):
    cfg = LinkConfig(delay=Constant(value_s=0.02), rate_bps=1e6, queue_packets=50)
    run = run_link(cfg, 4000, rate_hz=2000.0, size=125)
    queue = run.fates() == "queue"
    assert queue.sum() == run.model.stats.fates["queue"] > 1000
    assert run.model.in_flight <= 50
    assert (run.fates() != "queue").sum() + queue.sum() == 4000


def test_queue_bytes_and_seconds_limits(run_link):
    by_bytes = run_link(LinkConfig(delay=Constant(value_s=0.1), queue_bytes=50 * 133), 2000)
    assert by_bytes.model.in_flight <= 50 and by_bytes.model.stats.fates["queue"] == 1000  # 50 in, 50 out, …
    by_time = run_link(LinkConfig(delay=Constant(value_s=0.0), rate_bps=1e6, queue_s=0.05), 4000, rate_hz=2000.0, size=125)
    sojourn = by_time.due() - by_time.arrivals
    assert np.nanmax(sojourn) <= 0.05 and by_time.model.stats.fates["queue"] > 1000


@pytest.mark.parametrize(
    "cfg",
    [
        LinkConfig(delay=Constant(value_s=6.0)),
        LinkConfig(delay=Fluctuation(low_s=5.0, high_s=6.0, period_s=4.0), jitter=NormalJitter(jitter_s=0.01)),
        LinkConfig(delay=Constant(value_s=6.0), blackouts=Blackouts(policy="hold", windows=((10.0, 13.0),))),
    ],
    ids=["constant", "fluctuation+jitter", "hold"],
)
def test_automatic_queue_lets_6_s_at_1_khz_through(run_link, cfg):
    run = run_link(cfg, 20_000)
    assert run.model.stats.fates["queue"] == 0
    assert run.model.stats.fates["delivered"] == 20_000


def test_netem_default_queue_would_drop_6_s_at_1_khz(run_link):
    run = run_link(LinkConfig(delay=Constant(value_s=6.0), queue_packets=1000), 10_000)
    # 1000 packets fill the queue, then everything is dropped until they leave 6 s later
    assert run.model.stats.fates["queue"] == 8000


def test_automatic_limits_follow_the_documented_rule():
    limits = LinkConfig(delay=Constant(value_s=6.0), jitter=UniformJitter(jitter_s=0.5)).queue_limits()
    assert (limits.packets, limits.bytes, limits.seconds) == (13_000, 0, pytest.approx(13.0))
    assert LinkConfig().queue_limits().packets == 1000
    assert LinkConfig().queue_limits().seconds == 1.0


# --- duplication -------------------------------------------------------------------------


def test_duplication_rate_and_copies(run_link):
    p, n = 0.1, 20_000
    run = run_link(LinkConfig(delay=Constant(value_s=0.01), jitter=NormalJitter(jitter_s=0.001), duplicate=p), n)
    copies = [d for ds in run.decisions for d in ds[1:]]
    assert abs(len(copies) - n * p) <= 3 * math.sqrt(n * p * (1 - p))
    assert len(copies) == run.model.stats.copies
    assert all(d.copy == 1 and d.delivered for d in copies)
    assert all(len(ds) <= 2 and ds[0].copy == 0 for ds in run.decisions)
    originals = {ds[0].planned_delay_s for ds in run.decisions if len(ds) == 2}
    assert originals.isdisjoint(d.planned_delay_s for d in copies)  # each copy has its own jitter


# --- reproducibility and independence ----------------------------------------------------

FULL = LinkConfig(
    delay=Fluctuation(low_s=0.05, high_s=0.3, period_s=3.0),
    jitter=NormalJitter(jitter_s=0.01, correlation=0.6),
    loss=GilbertElliottLoss(p=0.02, r=0.3, loss_in_good=0.01),
    blackouts=Blackouts(rate_per_s=0.5, mean_duration_s=0.1),
    duplicate=0.05,
    ordering="free",
)


def test_same_seed_same_decisions_bit_for_bit(run_link):
    assert run_link(FULL, 5000, seed=11).key() == run_link(FULL, 5000, seed=11).key()


def test_different_seeds_and_directions_differ(run_link):
    base = run_link(FULL, 5000, seed=11).key()
    assert base != run_link(FULL, 5000, seed=12).key()
    assert base != run_link(FULL, 5000, seed=11, direction="backward").key()


@pytest.mark.parametrize(
    "change",
    [
        dict(duplicate=0.5),
        dict(jitter=None),
        dict(jitter=ParetoJitter(jitter_s=0.05)),
        dict(ordering="fifo", rate_bps=2e6),
        dict(delay=Constant(value_s=1.0)),
    ],
)
def test_other_impairments_do_not_change_which_packets_are_lost(run_link, change):
    lost = run_link(FULL, 20_000).fates() == "loss"
    assert lost.sum() > 500
    assert ((run_link(dataclasses.replace(FULL, **change), 20_000).fates() == "loss") == lost).all()


def test_reconfigure_to_the_same_config_changes_nothing(run_link):
    straight = run_link(FULL, 10_000, seed=4)
    model = LinkModel(FULL, seed=4, direction="forward")
    decisions = [model.admit(float(a), 133) for a in straight.arrivals[:5000]]
    model.reconfigure(dataclasses.replace(FULL))
    decisions += [model.admit(float(a), 133) for a in straight.arrivals[5000:]]
    assert straight.key() == type(straight)(model, straight.arrivals, decisions).key()


def test_reconfigure_keeps_ordering_and_in_flight_and_applies_the_new_delay():
    model = LinkModel(LinkConfig(delay=Constant(value_s=6.0)), seed=0, direction="forward")
    for k in range(3000):
        model.admit(k / 1000, 133)
    in_flight, last_due = model.in_flight, 2.999 + 6.0
    model.reconfigure(LinkConfig(delay=Constant(value_s=0.1), loss=GilbertElliottLoss(p=0.0)))
    assert model.in_flight == in_flight
    after = [model.admit(3.0 + k / 1000, 133)[0] for k in range(7000)]
    assert after[0].planned_delay_s == 0.1 and after[0].due_s == last_due  # fifo: waits behind the old packets
    assert after[-1].due_s == pytest.approx(3.0 + 6.999 + 0.1)


def test_reconfigure_keeps_the_loss_chain_state():
    stuck_bad = GilbertElliottLoss(p=1.0, r=1e-9)
    model = LinkModel(LinkConfig(loss=stuck_bad), seed=0, direction="forward")
    assert [model.admit(k * 1e-3, 10)[0].fate for k in range(3)] == ["delivered", "loss", "loss"]
    model.reconfigure(LinkConfig(loss=dataclasses.replace(stuck_bad, p=0.0)))
    assert model.admit(0.003, 10)[0].fate == "loss"  # still in the bad state


def test_arrivals_must_not_go_back():
    model = LinkModel(LinkConfig(), seed=0, direction="forward")
    model.admit(1.0, 10)
    with pytest.raises(ValueError, match="before the previous arrival"):
        model.admit(0.5, 10)


def test_unknown_direction_is_rejected():
    with pytest.raises(ValueError, match="direction"):
        LinkModel(LinkConfig(), seed=0, direction="sideways")


# --- trace replay --------------------------------------------------------------------------


def test_trace_lost_marks_lose_packets(run_link, tmp_path):
    path = tmp_path / "ping.txt"
    path.write_text("100\n120\nlost\n110\n", encoding="utf-8")  # ms, one per 0.5 s
    trace = Trace(path=str(path), column="rtt", scale=0.001, interval_s=0.5)
    run = run_link(LinkConfig(delay=trace), 2000)
    lost = (run.arrivals >= 1.0) & (run.arrivals < 1.5)
    assert (run.fates()[lost] == "trace-loss").all() and (run.fates()[~lost] == "delivered").all()
    assert run.planned()[0] == pytest.approx(0.05)
    kept = run_link(LinkConfig(delay=trace, trace_loss=False), 2000)
    assert (kept.fates() == "delivered").all()


def test_bench_helper_returns_a_cost():
    for cfg in BENCH_CONFIGS.values():
        cost = admit_cost_us(cfg, n=200)
        assert math.isfinite(cost) and cost > 0


def test_netem_replays_a_ping_log_with_its_lost_pings(run_link, tmp_path):
    # netem's link model reads traces through the same Trace: a lost icmp_seq loses the packets sent then
    path = tmp_path / "ping.txt"
    path.write_text(
        "[100.100] 64 bytes from h: icmp_seq=1 ttl=1 time=100 ms\n"
        "[100.350] 64 bytes from h: icmp_seq=2 ttl=1 time=100 ms\n"
        "[100.600] no answer yet for icmp_seq=3\n"
        "[100.850] 64 bytes from h: icmp_seq=4 ttl=1 time=100 ms\n",
        encoding="utf-8",
    )
    run = run_link(LinkConfig(delay=Trace(path=str(path), column="rtt")), 1000)
    lost = (run.arrivals >= 0.5) & (run.arrivals < 0.75)  # seq 3 sent at 0.5 s (between seq 2 and 4)
    assert (run.fates()[lost] == "trace-loss").all() and (run.fates()[~lost] == "delivered").all()
    assert run.planned()[0] == pytest.approx(0.05)
