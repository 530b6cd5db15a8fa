"""The secure profile's Zenoh configurations: a TLS router holding the access control, every process its client.

Topology: one ``wavetele router --zenoh-config router.json5`` listens on a TLS endpoint only;
master, slave, netem, recorder (and observers) run in client mode with ``--zenoh-config
<role>.json5``, so every sample crosses the router and is checked there. Mutual TLS makes
the router refuse any link whose certificate is not signed by the deployment CA; the access
control (``access_control`` in the router's config, subjects matched by certificate common
name) then lets each role put only on its own keys:

| role | may put / declare (ingress at the router) |
|---|---|
| master | ``m2s/sent``, ``state/master``, ``meta/master``; token ``alive/master``; queryable ``clock/master`` |
| slave | ``s2m/sent``, ``state/slave``, ``meta/slave``; token ``alive/slave``; queryable ``clock/slave`` |
| netem | ``m2s/recv``, ``s2m/recv``, ``netem/truth``, ``netem/state``, ``meta/netem``; token ``alive/netem``; queryable ``netem/control`` |
| record | ``meta/record``; token ``alive/record``; queryable ``record/status`` |
| operator | queries on ``netem/control`` (reading or changing netem) |
| every role | subscribe to, query liveliness of, and receive anything under ``wavetele/<session>/``; query ``clock/*`` and ``record/status`` |

Everything else is denied (``default_permission: "deny"``), including every key outside the
session. Verified against eclipse-zenoh 1.10 (see tests/security).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["acl", "client_config", "router_config", "write_profile"]

# what each role publishes, below wavetele/<session>/
PUTS = {
    "master": ["m2s/sent", "state/master", "meta/master"],
    "slave": ["s2m/sent", "state/slave", "meta/slave"],
    "netem": ["m2s/recv", "s2m/recv", "netem/truth", "netem/state", "meta/netem"],
    "record": ["meta/record"],
}
QUERYABLES = {"master": ["clock/master"], "slave": ["clock/slave"], "netem": ["netem/control"], "record": ["record/status"]}
MEMBERS = ("master", "slave", "netem", "record", "observer", "operator")
TX_QUEUE = 16  # as wavetele.kit.zenoh_session (a config file replaces those defaults)
_ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def acl(session: str) -> dict:
    """The router's ``access_control`` section for one session."""
    base = f"wavetele/{session}"
    rules = [
        {"id": "deliver", "permission": "allow", "flows": ["egress"], "messages": _ALL_MESSAGES, "key_exprs": [f"{base}/**"]},
        {
            "id": "listen",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [f"{base}/**"],
        },
        {
            "id": "ask",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query"],
            "key_exprs": [f"{base}/clock/*", f"{base}/record/status"],
        },
        {
            "id": "control-netem",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query"],
            "key_exprs": [f"{base}/netem/control"],
        },
    ]
    subjects = [{"id": "members", "cert_common_names": list(MEMBERS)}, {"id": "operator", "cert_common_names": ["operator"]}]
    policies = [
        {"rules": ["deliver", "listen", "ask"], "subjects": ["members"]},
        {"rules": ["control-netem"], "subjects": ["operator"]},
    ]
    for role, keys in PUTS.items():
        rules.append(
            {
                "id": f"{role}-put",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["put", "delete"],
                "key_exprs": [f"{base}/{k}" for k in keys],
            }
        )
        rules.append(
            {
                "id": f"{role}-alive",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["liveliness_token"],
                "key_exprs": [f"{base}/alive/{role}"],
            }
        )
        rules.append(
            {
                "id": f"{role}-serve",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["declare_queryable", "reply"],
                "key_exprs": [f"{base}/{k}" for k in QUERYABLES[role]],
            }
        )
        subjects.append({"id": role, "cert_common_names": [role]})
        policies.append({"rules": [f"{role}-put", f"{role}-alive", f"{role}-serve"], "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _tls(folder: Path, role: str, side: str) -> dict:
    return {
        "root_ca_certificate": str(folder / "ca.pem"),
        f"{side}_certificate": str(folder / f"{role}.pem"),
        f"{side}_private_key": str(folder / f"{role}.key"),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


def _queues() -> dict:
    return {"size": {p: TX_QUEUE for p in ("real_time", "interactive_high", "data")}}


def router_config(folder: Path, *, session: str, listen: str) -> dict:
    """The router: TLS listener only, mutual TLS, the session's ACL."""
    return {
        "mode": "router",
        "listen": {"endpoints": [f"tls/{listen}"]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": _tls(folder, "router", "listen"), "tx": {"queue": _queues()}}},
        "access_control": acl(session),
    }


def client_config(folder: Path, role: str, *, router: str) -> dict:
    """A process of ``role``: client of the router over mutual TLS, listening on nothing."""
    return {
        "mode": "client",
        "connect": {"endpoints": [f"tls/{router}"]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": _tls(folder, role, "connect"), "tx": {"queue": _queues()}}},
    }


_HEADER = """// wavetele secure profile ({what}); generated by `python -m wavetele.kit.security.certs`, see docs/security.md.
// Use: wavetele {cmd} --zenoh-config {name} --session {session}
"""


def write_profile(folder: Path, *, session: str, router: str, roles: tuple[str, ...]) -> dict[str, Path]:
    """Write ``<role>.json5`` for every role (the router's with the ACL); returns role → path."""
    out = {}
    for role in roles:
        conf = (
            router_config(folder, session=session, listen=router)
            if role == "router"
            else client_config(folder, role, router=router)
        )
        cmd = {"record": "record", "observer": "…", "operator": "netem --get-config"}.get(role, role)
        what = "router with access control" if role == "router" else f"{role}, client of the router"
        path = folder / f"{role}.json5"
        path.write_text(
            _HEADER.format(what=what, cmd=cmd, name=path.name, session=session) + json.dumps(conf, indent=2) + "\n",
            encoding="utf-8",
        )
        out[role] = path
    return out
