"""Delay traces as published: named CSV columns with units, ISO-8601 times, ping -D logs, gaps, the shipped example."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from wavetele.common.config import ConfigError
from wavetele.common.delay_profiles import Trace, load_trace
from wavetele.common.scenario import load_scenario

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "traces"


def test_named_csv_with_iso_times_rtt_in_ms_and_extra_columns(tmp_path):
    p = tmp_path / "rtt.csv"
    p.write_text(
        "probe,when,rtt_ms,ttl,dst\n"
        "17,2024-03-01T12:00:00Z,80.0,57,198.51.100.7\n"
        "17,2024-03-01T12:00:01.500Z,100.0,57,198.51.100.7\n"
        "17,2024-03-01T12:00:02Z,,57,198.51.100.7\n"  # lost ping: no value
        "17,2024-03-01T12:00:03+00:00,timeout,57,198.51.100.7\n"
        "17,2024-03-01T12:00:04.000Z,60.0,57,198.51.100.7\n",
        encoding="utf-8",
    )
    tr = load_trace(p, column="rtt", split=0.5, time_column="when", time_unit="iso8601", value_column="rtt_ms", value_unit="ms")
    assert tr.time_s.tolist() == [0.0, 1.5, 2.0, 3.0, 4.0]
    assert tr.lost.tolist() == [False, False, True, True, False]
    assert tr.delay_s[~tr.lost] == pytest.approx([0.04, 0.05, 0.03])
    assert tr.delay_at(0.75) == pytest.approx(0.045)  # linear between samples
    assert tr.delay_at(3.0) == pytest.approx(0.05 + (0.03 - 0.05) * (3.0 - 1.5) / 2.5)  # lost samples skipped
    assert tr.lost_at(2.5) and not tr.lost_at(1.9)


def test_named_csv_times_in_ms_values_in_us_one_way_semicolons_and_quotes(tmp_path):
    p = tmp_path / "owd.csv"
    p.write_text('"t";"owd_us";"note"\n1000;2500;"a; b"\n1250;3000;x\n1500;nan;y\n', encoding="utf-8")
    tr = load_trace(p, time_column="t", time_unit="ms", value_column="owd_us", value_unit="µs")
    assert tr.time_s.tolist() == [0.0, 0.25, 0.5]
    assert tr.delay_s[:2] == pytest.approx([0.0025, 0.003]) and tr.lost.tolist() == [False, False, True]


def test_a_missing_column_names_the_columns_and_a_near_one(tmp_path):
    p = tmp_path / "rtt.csv"
    p.write_text("timestamp,rtt,uplink\n1,2,3\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"no column 'rtt_ms'.*columns: timestamp, rtt, uplink.*did you mean 'rtt'"):
        load_trace(p, column="rtt", time_column="timestamp", value_column="rtt_ms")
    p.write_text("when,rtt\nyesterday,2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"line 2: expected an ISO-8601 time in column 'when', got 'yesterday'"):
        load_trace(p, column="rtt", time_column="when", time_unit="iso8601", value_column="rtt")


PING = """\
PING 192.0.2.1 (192.0.2.1) 56(84) bytes of data.
[1700000000.060000] 64 bytes from 192.0.2.1: icmp_seq=1 ttl=57 time=60.0 ms
[1700000000.270000] 64 bytes from 192.0.2.1: icmp_seq=2 ttl=57 time=70.0 ms
[1700000000.280000] 64 bytes from 192.0.2.1: icmp_seq=2 ttl=57 time=80.0 ms (DUP!)
[1700000000.400000] no answer yet for icmp_seq=3
[1700000000.890000] 64 bytes from 192.0.2.1: icmp_seq=5 ttl=57 time=90.0 ms

--- 192.0.2.1 ping statistics ---
5 packets transmitted, 3 received, +1 duplicates, 40% packet loss, time 402ms
"""


def test_ping_d_log_sends_times_lost_and_missing_sequence_numbers(tmp_path):
    p = tmp_path / "ping.txt"
    p.write_text(PING, encoding="utf-8")
    tr = load_trace(p, column="rtt", split=0.5)
    # send time = printed arrival − RTT: 0.0, 0.2, (3: no answer, 0.4), (4: missing, 0.6), 0.8
    assert tr.time_s == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8])
    assert tr.lost.tolist() == [False, False, True, True, False]
    assert tr.delay_s[~tr.lost] == pytest.approx([0.03, 0.035, 0.045])  # the duplicate's 80 ms ignored
    with pytest.raises(ConfigError, match="ping log holds round-trip times"):
        load_trace(p)  # column = "delay" would take RTTs for one-way delays


def test_ping_sequence_numbers_wrap(tmp_path):
    p = tmp_path / "ping.txt"
    lines = [
        f"[{1000 + i * 0.01 + 0.05:.6f}] 64 bytes from h: icmp_seq={(65534 + i) % 65536} ttl=1 time=50.0 ms" for i in range(4)
    ]
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tr = load_trace(p, column="rtt")
    assert len(tr.time_s) == 4 and not tr.lost.any() and tr.time_s == pytest.approx([0.0, 0.01, 0.02, 0.03])


def test_a_gap_longer_than_max_gap_s_is_lost(tmp_path):
    p = tmp_path / "owd.csv"
    p.write_text("t,d\n0,0.1\n1,0.1\n2,0.1\n10,0.3\n11,0.3\n", encoding="utf-8")
    plain = load_trace(p, time_column="t", value_column="d")
    assert not plain.lost_at(5.0) and plain.delay_at(6.0) == pytest.approx(0.2)
    gapped = load_trace(p, time_column="t", value_column="d", max_gap_s=3.0)
    assert gapped.lost_at(5.0) and gapped.lost_at(3.1) and not gapped.lost_at(2.5) and not gapped.lost_at(10.0)
    assert gapped.delay_at(6.0) == pytest.approx(0.2)  # the delay still bridges the gap for packets not lost


def test_trace_keys_that_do_not_go_together_are_refused():
    with pytest.raises(ValueError, match="iso8601' needs a time_column"):
        Trace(path="x.csv", time_unit="iso8601")
    with pytest.raises(ValueError, match="value_unit or scale"):
        Trace(path="x.csv", scale=0.001, value_unit="ms")
    with pytest.raises(ValueError, match="name the value_column"):
        Trace(path="x.csv", time_column="t")


def test_legacy_files_read_as_before(tmp_path):
    p = tmp_path / "ping.txt"
    p.write_text("100\n120\nlost\n110\n", encoding="utf-8")
    old = load_trace(p, column="rtt", split=0.5, interval_s=1.0, scale=0.001)
    new = load_trace(p, column="rtt", split=0.5, interval_s=1.0, value_unit="ms")
    assert old.time_s.tolist() == new.time_s.tolist() == [0.0, 1.0, 2.0, 3.0]
    assert np.array_equal(old.lost, new.lost) and old.delay_s[~old.lost].tolist() == [0.05, 0.06, 0.055]


def test_the_shipped_example_reads_the_published_excerpts():
    sc = load_scenario(EXAMPLE / "starlink-ping.toml")
    fwd = sc.network.forward.delay.trace()
    bwd = sc.network.backward.delay.trace()
    assert len(fwd.time_s) == 5 and not fwd.lost.any()  # 5 replies, icmp_seq 1–5
    assert fwd.delay_s == pytest.approx(np.array([60.6, 56.9, 62.0, 68.8, 65.1]) / 2000)
    assert fwd.time_s[1] == pytest.approx((0.421290 - 0.0569) - (0.410606 - 0.0606), abs=1e-9)
    assert len(bwd.time_s) == 6 and bwd.delay_s.max() == pytest.approx(0.0555) and bwd.time_s[0] == 0.0
    readme = (EXAMPLE / "README.md").read_text(encoding="utf-8")
    assert "CC BY-SA 4.0" in readme and "LENS" in readme and "10.1145/3625468.3652170" in readme


def test_the_documented_example_loads(tmp_path):
    import re

    doc = (EXAMPLE.parent / "scenario-reference.md").read_text(encoding="utf-8")
    block = re.findall(r"```toml\n(.*?)```", doc, flags=re.S)[0]
    (tmp_path / "rtt.csv").write_text(
        "probe,when,rtt_ms,ttl\n1,2024-01-01T00:00:00Z,50,5\n1,2024-01-01T00:00:09Z,60,5\n", encoding="utf-8"
    )
    (tmp_path / "ping.txt").write_text((EXAMPLE / "lens-starlink-ping.txt").read_text(encoding="utf-8"), encoding="utf-8")
    (tmp_path / "s.toml").write_text(block, encoding="utf-8")
    sc = load_scenario(tmp_path / "s.toml")
    fwd = sc.network.forward.delay.trace()
    assert fwd.time_s.tolist() == [0.0, 4.5, 9.0] and fwd.lost.tolist() == [False, True, False]  # the 9 s silence: lost
    assert len(sc.network.backward.delay.trace().time_s) == 5
