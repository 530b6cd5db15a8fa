"""Before a publishing process closes its Zenoh session: wait until the recorder has what it sent.

Closing a session drops whatever still waits in its transmit queue. Measured here: with the
recorder stopped for 1 s just before the stations' last tick, the file lacked the last 525
wave packets of the master and 459 of the slave (a 0.3 s stop lost nothing). So each
publisher ends with a final meta record carrying a nonce and asks the recorder, by its status
query, until it says it has taken that record in. A link delivers in order, and its priorities
are served highest first, so the final record (data priority, the lowest we use) arrives after
everything the process published before it.
"""

from __future__ import annotations

import json
import os
import socket
import time
from typing import Any

import msgpack
import zenoh

from wavetele.common.keys import SessionKeys

__all__ = ["FINAL", "RECORD_WAIT_S", "RecorderWatch", "wait_until_recorded"]

RECORD_WAIT_S = 5.0  # how long a process waits for the recorder at its end (wavetele run allows 10 s)
FINAL = "final"  # the meta field whose value the recorder lists in its status once it has the record
_POLL_S = 0.02
_QUERY_TIMEOUT_S = 0.5


def wait_until_recorded(
    session: zenoh.Session, keys: SessionKeys, meta_pub: zenoh.Publisher, meta: dict[str, Any], *, timeout_s: float
) -> str:
    """Publish the final meta record, wait for every recorder of the session to confirm it.

    Returns how it ended, for the process's summary: 'no recorder', 'confirmed in N ms' or
    'not confirmed after N s'."""
    if not _recorders(session, keys):
        return "no recorder"
    nonce = f"{meta.get('role')}@{socket.gethostname()}:{os.getpid()}:{time.time_ns()}"
    started = time.monotonic()
    meta_pub.put(msgpack.packb({**meta, FINAL: nonce, "t_ns": time.time_ns()}))
    while time.monotonic() - started < timeout_s:
        finals = _finals(session, keys)
        if finals and all(nonce in f for f in finals):
            return f"confirmed in {(time.monotonic() - started) * 1e3:.0f} ms"
        time.sleep(_POLL_S)
    return f"not confirmed after {timeout_s:g} s"


class RecorderWatch:
    """Is a recorder of the session in sight? Its liveliness token comes after its subscriber, so once this
    session sees the token, what it publishes for the recording has a route to it."""

    def __init__(self, session: zenoh.Session, keys: SessionKeys):
        self.seen = False
        self._sub = session.liveliness().declare_subscriber(keys.alive("record"), self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.seen = True

    def __call__(self) -> bool:
        return self.seen

    def undeclare(self) -> None:
        self._sub.undeclare()


def _recorders(session: zenoh.Session, keys: SessionKeys) -> bool:
    replies = session.liveliness().get(keys.alive("record"), timeout=_QUERY_TIMEOUT_S)
    return any(r.ok is not None for r in replies)


def _finals(session: zenoh.Session, keys: SessionKeys) -> list[set[str]]:
    """The final nonces each replying recorder has taken in."""
    out = []
    for reply in session.get(keys.record_status, timeout=_QUERY_TIMEOUT_S):
        if reply.ok is None:
            continue
        try:
            out.append(set(json.loads(reply.ok.payload.to_bytes()).get("finals", [])))
        except (ValueError, AttributeError):  # a status we cannot read confirms nothing
            out.append(set())
    return out
