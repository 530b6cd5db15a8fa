"""The secure profile across two network namespaces: mutual TLS keeps strangers out, the ACL keeps members in their lane.

Namespace B ("the robot's machine"): the TLS router holding the access control, and the slave.
Namespace A ("the operator's machine", also the shared network's other hosts): master, netem
and the attacker. All wavetele processes are clients of the router with their own certificate
(``python -m wavetele.kit.security.certs``). Checked:

* no certificate, a certificate from another CA (even with CN ``master``), or plain TCP: no link;
* a member without publishing rights (``observer``) can listen, but its packets on the slave's
  input never arrive and netem's control does not answer it;
* an allowed peer (netem's certificate) can publish there, and its forged packets for another
  session, replays of captured packets, forged incarnations and sequence jumps are each refused
  by the protocol guards, counted by reason in the slave's summary;
* master and slave run normally through all of it (clock sync, 1 kHz, netem in between).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from e2e.netns import namespace_pair, why_unavailable
from e2e.procs import WAVETELE, procs, wait_for
from faults.runs import ROOT, write_scenario

from wavetele.kit.security.certs import available_backend, make_ca, make_cert, make_material
from wavetele.kit.security.profile import acl, client_config, write_profile

pytestmark = pytest.mark.timeout(60)
REASON = why_unavailable()
BACKEND = available_backend()
PORT = 7448


def _json5(path: Path, conf: dict) -> Path:
    path.write_text(json.dumps(conf, indent=2), encoding="utf-8")
    return path


def test_the_generated_configs_are_accepted_by_zenoh(tmp_path):
    if BACKEND is None:
        pytest.skip("no certificate backend: neither the cryptography package nor openssl")
    make_material(tmp_path, hosts=("10.0.0.2",))
    paths = write_profile(tmp_path, session="s1", router="10.0.0.2:7448", roles=("router", "master", "observer"))
    for role, path in paths.items():
        conf = zenoh.Config.from_file(str(path))
        assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True, role
    router = zenoh.Config.from_file(str(paths["router"]))
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"
    assert json.loads(router.get_json("listen/endpoints")) == ["tls/10.0.0.2:7448"]


def test_the_acl_grants_each_role_only_its_own_keys():
    a = acl("s1")
    rules = {r["id"]: r for r in a["rules"]}
    grants = {
        p["subjects"][0]: [
            k
            for rid in p["rules"]
            for k in rules[rid]["key_exprs"]
            if "put" in rules[rid]["messages"] and "ingress" in rules[rid]["flows"]
        ]
        for p in a["policies"]
    }
    assert grants["master"] == ["wavetele/s1/m2s/sent", "wavetele/s1/state/master", "wavetele/s1/meta/master"]
    assert "wavetele/s1/m2s/recv" in grants["netem"] and "wavetele/s1/m2s/sent" not in grants["netem"]
    assert grants.get("members") == [] and "observer" not in grants
    assert all(k.startswith("wavetele/s1/") for r in a["rules"] for k in r["key_exprs"])


@pytest.mark.skipif(BACKEND is None, reason="no certificate backend: neither the cryptography package nor openssl")
def test_the_certificate_command_makes_verifiable_material(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "wavetele.kit.security.certs",
            str(tmp_path / "m"),
            "--session",
            "lab",
            "--router",
            "192.0.2.7:7448",
            "--roles",
            "router",
            "slave",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (tmp_path / "m").iterdir())
    assert names == ["ca.key", "ca.pem", "router.json5", "router.key", "router.pem", "slave.json5", "slave.key", "slave.pem"]
    assert (tmp_path / "m" / "slave.key").stat().st_mode & 0o077 == 0, "private keys are readable by others"
    if shutil.which("openssl"):
        v = subprocess.run(
            ["openssl", "verify", "-CAfile", str(tmp_path / "m" / "ca.pem"), str(tmp_path / "m" / "slave.pem")],
            capture_output=True,
            text=True,
        )
        assert v.returncode == 0 and "OK" in v.stdout
        text = subprocess.run(
            ["openssl", "x509", "-in", str(tmp_path / "m" / "router.pem"), "-noout", "-text"], capture_output=True, text=True
        ).stdout
        assert "CN = router" in text and "IP Address:192.0.2.7" in text


@pytest.mark.e2e
@pytest.mark.netns
@pytest.mark.skipif(REASON is not None, reason=f"network namespaces unavailable: {REASON}")
@pytest.mark.skipif(BACKEND is None, reason="TLS material cannot be made: neither the cryptography package nor openssl")
@pytest.mark.timeout(240)
def test_strangers_cannot_connect_and_members_cannot_disturb(tmp_path):
    session = "secure"
    certs, evil = tmp_path / "certs", tmp_path / "evil"
    with namespace_pair() as net, procs(tmp_path) as ps:
        router_ep = f"{net.addr_b}:{PORT}"
        make_material(certs, hosts=(net.addr_b,))
        cfg = write_profile(certs, session=session, router=router_ep, roles=("router", "master", "slave", "netem", "observer"))
        make_ca(evil, name="someone-else")
        make_cert(evil, "master", hosts=(net.addr_b,))
        strangers = {
            "foreign-ca": _json5(tmp_path / "foreign.json5", client_config(evil, "master", router=router_ep)),
            "no-certificate": _json5(
                tmp_path / "nocert.json5",
                {
                    **client_config(certs, "master", router=router_ep),
                    "transport": {"link": {"tls": {"root_ca_certificate": str(certs / "ca.pem"), "enable_mtls": True}}},
                },
            ),
            "plain-tcp": _json5(
                tmp_path / "tcp.json5",
                {"mode": "client", "connect": {"endpoints": [f"tcp/{router_ep}"]}, "scouting": {"multicast": {"enabled": False}}},
            ),
        }
        sc = write_scenario(tmp_path / "sc.toml", 60.0)
        in_a, in_b = net.exec_prefix(net.a), net.exec_prefix(net.b)
        station = ["--duration", "0", "--session", session, "--quiet"]
        ps.start("router", [*WAVETELE, "router", "--zenoh-config", str(cfg["router"]), "--session", session], prefix=in_b)
        # clients give up when the router is not there yet
        wait_for(lambda: "listening on" in ps.log("router"), 60, "the router's TLS listener")
        ps.start(
            "slave",
            [
                *WAVETELE,
                "slave",
                str(sc),
                *station,
                "--zenoh-config",
                str(cfg["slave"]),
                "--summary-json",
                str(tmp_path / "slave.json"),
            ],
            prefix=in_b,
        )
        ps.start(
            "netem",
            [*WAVETELE, "netem", "--scenario", str(sc), "--session", session, "--zenoh-config", str(cfg["netem"])],
            prefix=in_a,
        )
        ps.start(
            "master",
            [
                *WAVETELE,
                "master",
                str(sc),
                *station,
                "--zenoh-config",
                str(cfg["master"]),
                "--summary-json",
                str(tmp_path / "master.json"),
            ],
            prefix=in_a,
        )

        attacker_env = [*in_a, "env", f"PYTHONPATH={Path(__file__).resolve().parents[1]}"]  # it imports faults.*
        results = {}
        for name, path in strangers.items():
            out = tmp_path / f"{name}.result.json"
            ps.start(
                name, [sys.executable, "-m", "security.attacker", "connect", str(path), "--out", str(out)], prefix=attacker_env
            )
            assert ps.wait(name, 60) == 0, ps.log(name)
            results[name] = json.loads(out.read_text())
        out = tmp_path / "inject.result.json"
        ps.start(
            "attack",
            [
                sys.executable,
                "-m",
                "security.attacker",
                "inject",
                str(cfg["observer"]),
                "--peer",
                str(certs / "netem.json5"),
                "--session",
                session,
                "--out",
                str(out),
            ],
            prefix=attacker_env,
        )
        assert ps.wait("attack", 150) == 0, ps.log("attack")
        attack = json.loads(out.read_text())
        for role in ("master", "slave", "netem", "router"):
            assert ps.procs[role].poll() is None, f"{role} died:\n{ps.log(role)}"
        assert ps.stop("master") == 0 and ps.stop("slave") == 0, ps.log("slave")
        wait_for(lambda: (tmp_path / "slave.json").exists(), 10, "the slave's summary")

    for name, r in results.items():
        assert r["connected"] is False, f"{name} got a link to the router: {r}"
    assert attack["observer_heard_state"] > 100, "the observer is a member: it may listen"
    assert attack["observer_sent"] == 300
    assert attack["observer_control_replies"] == 0, "netem's control answered a member without the operator role"
    slave = json.loads((tmp_path / "slave.json").read_text())
    master = json.loads((tmp_path / "master.json").read_text())
    drops, gate = slave["rx_drops"], slave["gate"]
    assert "version" not in drops, f"the observer's packets reached the slave: {drops}"
    sent = attack["peer_sent"]
    counted = {**drops, **{k: v for k, v in gate.items() if k not in ("newest", "late")}}
    assert {r: counted.get(r, 0) for r in sent} == sent, f"sent {sent}, counted {counted}"
    assert gate["newest"] > 5000 and master["gate"]["newest"] > 5000, (gate, master["gate"])
    assert slave["clock_offset_ns"] is not None
    from faults.report import report

    report("security-netns", strangers=results, attack=attack, slave_rejected=counted, slave_newest=gate["newest"])
