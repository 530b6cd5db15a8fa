"""The Zenoh key-expression layout of a session, all under ``wavetele/<session>/``.

| key | publisher | payload |
|---|---|---|
| ``m2s/sent``, ``s2m/sent`` | master, slave | wave packet (msgpack) as sent |
| ``m2s/recv``, ``s2m/recv`` | netem (or nobody when direct) | the same bytes after the network |
| ``state/master``, ``state/slave`` | master, slave | batch every 20 ms: a telemetry row per tick and the wave packets sent (``batch``) |
| ``status/master``, ``status/slave`` | master, slave | a small map 20 times a second: the peer's proof of life, the status line |
| ``netem/truth`` | netem | batch every 20 ms: one row per packet fate (``batch``) |
| ``netem/control`` | netem (queryable) | get / set the running configuration (JSON) |
| ``netem/state`` | netem | configuration and counters, once a second (msgpack) |
| ``clock/master``, ``clock/slave`` | master, slave (queryables) | NTP-style four-timestamp replies |
| ``meta/<role>`` | every process | session parameters, once a second (msgpack) |
| ``log/<role>`` | every process (``wavetele.kit.logs``) | one ``logging`` record per message (msgpack: ``t_ns``, ``level``, ``name``, ``msg``…), a few a second at most |
| ``record/status`` | recorder (queryable) | live counters: messages, drops, queue (JSON) |
| ``alive/<role>`` | every process (liveliness token) | — |
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = [
    "BACKWARD",
    "DIRECTIONS",
    "FORWARD",
    "ROLES",
    "Direction",
    "SessionKeys",
    "direction_of",
    "session_of",
    "suffix_of",
    "valid_session",
]

ROOT = "wavetele"


@dataclass(frozen=True)
class Direction:
    """One direction of the link, by each of the names it goes by."""

    key: str  # in key expressions: ``m2s`` / ``s2m``
    link: str  # netem's and the network model's name: ``forward`` / ``backward``
    code: int  # on the wire (``dir`` of a wave packet): 0 / 1
    stream: int  # the network model's random-stream id (fixed forever: changing it changes every seeded run)
    sender: str
    receiver: str


FORWARD = Direction("m2s", "forward", 0, 1, "master", "slave")
BACKWARD = Direction("s2m", "backward", 1, 2, "slave", "master")
DIRECTIONS = (FORWARD, BACKWARD)


def direction_of(name: str | int) -> Direction:
    """The direction any of its names (``m2s``, ``forward``, wire code 0) stands for; KeyError if none."""
    for d in DIRECTIONS:
        if name in (d.key, d.link) or (isinstance(name, int) and not isinstance(name, bool) and name == d.code):
            return d
    raise KeyError(name)


ROLES = ("master", "slave", "netem", "record", "replay", "run", "router")
_SESSION = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def _ours(topic: str) -> list[str] | None:
    """``[root, session, rest]`` of a ``wavetele/<session>/<rest>`` topic (a leading ``/`` is ignored), else None."""
    parts = topic.lstrip("/").split("/", 2)
    return parts if len(parts) == 3 and parts[0] == ROOT else None


def suffix_of(topic: str) -> str:
    """The key below ``wavetele/<session>/`` (the whole topic if it is not one of ours)."""
    parts = _ours(topic)
    return topic if parts is None else parts[2]


def session_of(topic: str) -> str | None:
    """The ``<session>`` of a ``wavetele/<session>/…`` topic, None if it is not one of ours."""
    parts = _ours(topic)
    return None if parts is None else parts[1]


def valid_session(name: str) -> str:
    """A session name usable in a key expression (letters, digits, ``_ . -``; 1–64 chars)."""
    if not _SESSION.match(name):
        raise ValueError(f"session name {name!r} must be 1–64 characters of letters, digits, '_', '.', '-'")
    return name


@dataclass(frozen=True)
class SessionKeys:
    session: str

    def __post_init__(self) -> None:
        valid_session(self.session)

    @property
    def base(self) -> str:
        return f"{ROOT}/{self.session}"

    @property
    def all(self) -> str:
        return f"{self.base}/**"

    @property
    def recorded(self) -> tuple[str, ...]:
        """What a recorder subscribes to: batches, meta, netem's reports and the logs, not the real-time wave keys or status."""
        return (f"{self.base}/state/*", f"{self.base}/netem/*", f"{self.base}/meta/*", f"{self.base}/log/*")

    def sent(self, direction: str) -> str:
        return f"{self.base}/{direction}/sent"

    def recv(self, direction: str) -> str:
        return f"{self.base}/{direction}/recv"

    def state(self, role: str) -> str:
        return f"{self.base}/state/{role}"

    def status(self, role: str) -> str:
        return f"{self.base}/status/{role}"

    def clock(self, role: str) -> str:
        return f"{self.base}/clock/{role}"

    def meta(self, role: str) -> str:
        return f"{self.base}/meta/{role}"

    def log(self, role: str) -> str:
        return f"{self.base}/log/{role}"

    def alive(self, role: str) -> str:
        return f"{self.base}/alive/{role}"

    @property
    def alive_all(self) -> str:
        return f"{self.base}/alive/*"

    @property
    def truth(self) -> str:
        return f"{self.base}/netem/truth"

    @property
    def netem_control(self) -> str:
        return f"{self.base}/netem/control"

    @property
    def netem_state(self) -> str:
        return f"{self.base}/netem/state"

    @property
    def record_status(self) -> str:
        return f"{self.base}/record/status"
