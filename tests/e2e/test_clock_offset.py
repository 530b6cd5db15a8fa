"""Clock synchronisation end to end: a slave whose clock is 3 s off still measures the true delay."""

from __future__ import annotations

import json

import numpy as np
import pytest
from faults.runs import run_with_actions
from wavetele.common.scenario import apply_overrides, load_scenario

from wavetele.kit.tomlout import dumps
from wavetele.recording.reader import Recording
from wavetele.recording.series import station_table, truth_table

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

OFFSET_S = 3.0
DELAY_S = 0.08


def test_timestamp_delay_agrees_with_netem_despite_a_clock_offset(tmp_path):
    sc = apply_overrides(
        load_scenario("short-delay"), ["run.duration_s=8", f'network.forward.delay={{kind = "constant", value_s = {DELAY_S}}}']
    )
    path = tmp_path / "scenario.toml"
    path.write_text(dumps(sc.to_dict()), encoding="utf-8")
    res = run_with_actions(path, tmp_path / "run", "clock", extra_args={"slave": ["--clock-offset-s", str(OFFSET_S)]})
    assert res.code == 0, res.error

    # the slave learned the offset (its clock is ahead: master clock − slave clock = −3 s)
    summary = json.loads((res.out / "slave.summary.json").read_text())
    assert summary["clock_offset_ns"] == pytest.approx(-OFFSET_S * 1e9, abs=1e6)

    rec = Recording(res.out / "run.mcap")
    slave = station_table(rec, "slave")
    sent_ns = dict(
        zip(rec.array("m2s/sent", "seq").astype(int).tolist(), rec.array("m2s/sent", "send_ns").astype(int).tolist(), strict=True)
    )
    fwd = truth_table(rec)["m2s"]
    delivered = fwd["fate"] == "delivered"
    applied = dict(
        zip(fwd["seq"][delivered].tolist(), ((fwd["release_ns"] - fwd["arrival_ns"])[delivered] / 1e9).tolist(), strict=True)
    )

    # ticks at which a new packet was taken, once the first clock exchanges are in (the slave's clock
    # runs 3 s ahead, so it starts 3 s early)
    seq = slave["rx_seq"].astype(int)
    fresh = (slave["t"] > 3.5) & (slave["rx_n"] > 0) & (np.diff(seq, prepend=-1) != 0)
    rows = [
        (tau, t_ns, q)
        for tau, t_ns, q in zip(slave["tau_ts"][fresh], slave["t_ns"][fresh].astype(int), seq[fresh], strict=True)
        if q in sent_ns and q in applied
    ]
    assert len(rows) > 1000  # ticks that took a new packet: 1490–2330 seen
    tau, t_ns, q = (np.array(c) for c in zip(*rows, strict=True))
    # the timestamp delay is the true one: from the master's send time to the slave's tick that took the
    # packet, both on the true clock (the slave's minus the 3 s we gave it), to within 1 ms
    true_s = (t_ns - round(OFFSET_S * 1e9) - np.array([sent_ns[x] for x in q])) / 1e9
    assert np.percentile(np.abs(tau - true_s), 99) < 1e-3, np.percentile(np.abs(tau - true_s), 99)
    # and it is netem's applied delay plus what the loop adds: the hops, the master's step and the wait
    # for the slave's next tick (a few ms at most on a busy machine)
    extra = tau - np.array([applied[x] for x in q])
    assert 0.0 < np.median(extra) < 5e-3, np.median(extra)
