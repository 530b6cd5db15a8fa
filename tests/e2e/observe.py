"""A test's own Zenoh session that watches the stations' telemetry (a row per tick, in batches) as they publish."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Iterator

import zenoh
from wavetele.common.batch import unpack_batch


class Observer:
    def __init__(self, session: zenoh.Session, base: str):
        self.lock = threading.Lock()
        self.rows: dict[str, list[dict]] = {"master": [], "slave": []}
        self._subs = [session.declare_subscriber(f"{base}/state/{role}", self._cb(role)) for role in ("master", "slave")]

    def _cb(self, role: str):
        def cb(sample: zenoh.Sample) -> None:
            rows = unpack_batch(sample.payload.to_bytes()).maps()
            rx_ns = time.time_ns()
            for row in rows:
                row["rx_ns"] = rx_ns
            with self.lock:
                self.rows[role].extend(rows)

        return cb

    def since(self, role: str, t_ns: int) -> list[dict]:
        with self.lock:
            return [r for r in self.rows[role] if r["t_ns"] >= t_ns]

    def latest(self, role: str) -> dict | None:
        with self.lock:
            return self.rows[role][-1] if self.rows[role] else None


@contextlib.contextmanager
def observer(connect: str, base: str) -> Iterator[Observer]:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    with zenoh.open(conf) as session:
        yield Observer(session, base)
