"""Master and slave on two "machines": network namespaces joined by a veth pair, real IP between them."""

from __future__ import annotations

import json

import pytest
from e2e.netns import namespace_pair, why_unavailable
from e2e.procs import WAVETELE, procs

pytestmark = [pytest.mark.e2e, pytest.mark.netns]
REASON = why_unavailable()


@pytest.mark.skipif(REASON is not None, reason=f"network namespaces unavailable: {REASON}")
@pytest.mark.timeout(90)
def test_master_and_slave_in_two_namespaces(tmp_path):
    with namespace_pair() as net, procs(tmp_path) as ps:
        slave_ep = f"tcp/{net.addr_b}:7447"
        common = ["paper-fig4", "--direct", "--duration", "4", "--session", "xmachine", "--quiet"]
        ps.start(
            "slave",
            [*WAVETELE, "slave", *common, "--listen", slave_ep, "--summary-json", str(tmp_path / "s.json")],
            prefix=net.exec_prefix(net.b),
        )
        ps.start(
            "master",
            [
                *WAVETELE,
                "master",
                *common,
                "--listen",
                f"tcp/{net.addr_a}:0",
                "--connect",
                slave_ep,
                "--summary-json",
                str(tmp_path / "m.json"),
            ],
            prefix=net.exec_prefix(net.a),
        )
        assert ps.wait("master", 60) == 0, ps.log("master")
        assert ps.wait("slave", 60) == 0, ps.log("slave")
    slave = json.loads((tmp_path / "s.json").read_text())
    master = json.loads((tmp_path / "m.json").read_text())
    # both streams crossed the veth: the slave held the master's packets and vice versa
    assert slave["gate"].get("newest", 0) > 3000, slave
    assert master["gate"].get("newest", 0) > 3000, master
    assert slave["clock_offset_ns"] is not None and abs(slave["clock_offset_ns"]) < 5_000_000
