"""The proxy without its transport: admission through the link models, truth records, tallies.

Zenoh, threads and the release clock stay in ``netem.proxy``; this module only maps wall-clock
nanoseconds onto each direction's :class:`LinkModel` (t = 0 at ``epoch_ns``) and keeps the
books. Tests drive it directly with chosen arrival times, so the code path that decides a
packet's fate in a run is the one whose reproducibility they check.

Threads: :meth:`Netem.arrive` and :meth:`Netem.released` run on the release thread (the proxy
takes arrivals there), :meth:`Netem.reconfigure` on the control thread (a lock per direction
keeps it apart from admissions), :meth:`Netem.abandoned` once the release thread has stopped.
Several threads calling ``arrive`` would also be safe.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import msgpack
from wavetele.common.config import to_dict
from wavetele.common.histogram import Histogram
from wavetele.common.keys import DIRECTIONS as ALL_DIRECTIONS
from wavetele.common.keys import direction_of
from wavetele.common.network import LinkModel, NetworkConfig
from wavetele.common.packets import layout_seq

__all__ = ["DIRECTIONS", "TRUTH_FIELDS", "Copy", "Netem", "Pair", "TruthRecord", "payload_seq"]

DIRECTIONS = tuple(d.link for d in ALL_DIRECTIONS)


@dataclass(frozen=True, slots=True)
class Pair:
    """Packets on ``source`` go through ``direction``'s link and leave on ``target``."""

    direction: str
    source: str
    target: str


@dataclass(slots=True)
class Copy:
    """One copy of one packet waiting for its release."""

    pair: Pair
    key: str
    seq: int
    n: int
    copy: int
    payload: bytes
    arrival_ns: int
    planned_delay_s: float
    due_ns: int


def payload_seq(payload: bytes) -> int | None:
    """The ``seq`` of a msgpack map payload, when it has an integer one; never raises."""
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # any bytes can come in: msgpack raises several kinds of error
        return None
    if isinstance(d, dict):
        seq = d.get("seq")
        if isinstance(seq, int) and not isinstance(seq, bool):
            return seq
    return None


LEAD_WINDOW = 1000  # ``min_lead_ns`` covers the last 1000–2000 delivered copies
_NO_LEAD = 2**63 - 1
MODEL_TIMED_EVERY = 16  # one admission in this many is timed (``model_us``): two clock reads and a histogram each


class _Link:
    """One direction: its model, the lock around it, and its tallies."""

    def __init__(self, direction: str, net: NetworkConfig):
        self.code = direction_of(direction).code  # the wire's ``dir`` of its wave packets
        self.model = LinkModel(getattr(net, direction), seed=net.seed, direction=direction)
        self.lock = threading.Lock()
        self.last_s = -math.inf
        self.n = 0
        self.too_large = 0  # fate too-large: refused before the model
        self.model_ns = Histogram()  # under the lock
        self.released = 0  # release thread
        self.applied_ns = Histogram()  # release thread
        self.lateness_ns = Histogram()  # release thread
        self.shutdown = 0  # fate shutdown: in flight at exit (after the release thread stopped)


class Netem:
    """Admission and book-keeping of every packet of every pair.

    ``schedule(due_ns, copy)`` receives each delivered copy; ``truth(record)`` receives one
    ``TruthRecord`` per copy: at admission for dropped ones, at release (or exit) for the others.
    ``session``: the wave packets' session, whose fixed layout gives their ``seq`` without a msgpack
    decode (any other payload is decoded).
    """

    def __init__(
        self,
        net: NetworkConfig,
        *,
        epoch_ns: int,
        schedule: Callable[[int, Copy], None],
        truth: Callable[[dict[str, Any]], None],
        max_bytes: int = 65536,
        session: str | None = None,
    ):
        self._set_net(net)
        self.session = session
        self.epoch_ns = epoch_ns
        self.max_bytes = max_bytes
        self._schedule = schedule
        self._truth = truth
        self._links = {d: _Link(d, net) for d in DIRECTIONS}
        # the shortest lead (due − arrival) of the delivered copies, in two buckets of LEAD_WINDOW: the previous
        # and the current; a hint for how soon after arrival a packet must be taken (a race between threads
        # calling ``arrive`` can only lose one copy's lead)
        self._leads = [_NO_LEAD, _NO_LEAD]
        self._lead_count = 0

    def arrive(self, pair: Pair, key: str, payload: bytes, arrival_ns: int) -> None:
        """Admit a packet that arrived on ``key`` (matching ``pair.source``) at ``arrival_ns``."""
        link = self._links[pair.direction]
        size = len(payload)
        seq = None
        if size <= self.max_bytes:
            if self.session is not None:
                seq = layout_seq(payload, self.session, link.code)
            if seq is None:
                seq = payload_seq(payload)
        with link.lock:
            n = link.n
            link.n += 1
            if seq is None:
                seq = n
            if size > self.max_bytes:
                link.too_large += 1
                decisions = None
            else:
                # the model wants non-decreasing arrivals; pairs sharing a direction may interleave slightly out of order
                t = max((arrival_ns - self.epoch_ns) / 1e9, link.last_s)
                link.last_s = t
                if n % MODEL_TIMED_EVERY:
                    decisions = link.model.admit(t, size)
                else:
                    start = time.perf_counter_ns()
                    decisions = link.model.admit(t, size)
                    link.model_ns.add(time.perf_counter_ns() - start)
        if decisions is None:
            self._truth(_record(pair.direction, key, seq, n, 0, size, arrival_ns, math.nan, None, None, "too-large"))
            return
        for d in decisions:
            if d.fate == "delivered":
                due_ns = self.epoch_ns + round(d.due_s * 1e9)
                self._lead(due_ns - arrival_ns)
                self._schedule(due_ns, Copy(pair, key, seq, n, d.copy, payload, arrival_ns, d.planned_delay_s, due_ns))
            else:
                self._truth(_record(pair.direction, key, seq, n, d.copy, size, arrival_ns, d.planned_delay_s, None, None, d.fate))

    def _lead(self, lead_ns: int) -> None:
        leads = self._leads
        if lead_ns < leads[1]:
            leads[1] = lead_ns
        self._lead_count += 1
        if self._lead_count >= LEAD_WINDOW:
            self._lead_count = 0
            self._leads = [leads[1], _NO_LEAD]

    def min_lead_ns(self) -> int | None:
        """The shortest lead (due − arrival) among the last 1000–2000 delivered copies; None before the first."""
        lead = min(self._leads)
        return None if lead == _NO_LEAD else lead

    def released(self, c: Copy, release_ns: int) -> None:
        """Book a copy handed to the transport at ``release_ns`` (release thread only)."""
        link = self._links[c.pair.direction]
        link.released += 1
        link.applied_ns.add(release_ns - c.arrival_ns)
        link.lateness_ns.add(release_ns - c.due_ns)
        self._truth(
            _record(
                c.pair.direction,
                c.key,
                c.seq,
                c.n,
                c.copy,
                len(c.payload),
                c.arrival_ns,
                c.planned_delay_s,
                c.due_ns,
                release_ns,
                "delivered",
            )
        )

    def abandoned(self, copies: list[Copy]) -> None:
        """Book copies still in flight when the proxy stopped without draining."""
        for c in copies:
            self._links[c.pair.direction].shutdown += 1
            self._truth(
                _record(
                    c.pair.direction,
                    c.key,
                    c.seq,
                    c.n,
                    c.copy,
                    len(c.payload),
                    c.arrival_ns,
                    c.planned_delay_s,
                    c.due_ns,
                    None,
                    "shutdown",
                )
            )

    def reconfigure(self, net: NetworkConfig) -> None:
        """Apply a new configuration (same seed) to the links whose part changed, keeping their state."""
        if net.seed != self.net.seed:
            raise ValueError(f"the seed cannot change while running ({self.net.seed} → {net.seed})")
        for d, link in self._links.items():
            cfg = getattr(net, d)
            if cfg != getattr(self.net, d):
                with link.lock:
                    link.model.reconfigure(cfg)
        self._set_net(net)

    def _set_net(self, net: NetworkConfig) -> None:
        """The configuration, with its plain form and hash for reports (computed once each: ~1 ms)."""
        self.config_dict = to_dict(net)
        self.config_hash = net.config_hash()
        self.net = net

    def summary(self) -> dict[str, dict[str, Any]]:
        """Counts per fate, in-flight copies, applied delay (s), release lateness (µs) and model cost (µs), per direction."""
        out = {}
        for d, link in self._links.items():
            fates = dict(link.model.stats.fates)
            accepted = fates["delivered"]
            fates["delivered"] = link.released
            fates["too-large"] = link.too_large
            fates["shutdown"] = link.shutdown
            out[d] = {
                "packets": link.n,
                "fates": fates,
                "in_flight": max(0, accepted - link.released - link.shutdown),
                "applied_delay_s": link.applied_ns.summary(1e-9),
                "lateness_us": link.lateness_ns.summary(1e-3),
                "model_us": link.model_ns.summary(1e-3),  # of one admission in MODEL_TIMED_EVERY
            }
        return out


class TruthRecord(NamedTuple):
    """What netem did with one copy of one packet (a row of ``netem/truth``)."""

    key: str
    dir: str
    seq: int
    n: int
    copy: int
    size: int
    arrival_ns: int
    planned_delay_s: float
    due_ns: int | None
    release_ns: int | None
    lateness_ns: int | None
    fate: str


TRUTH_FIELDS = TruthRecord._fields  # a batch carries its rows in this order


def _record(
    direction: str,
    key: str,
    seq: int,
    n: int,
    copy: int,
    size: int,
    arrival_ns: int,
    planned_delay_s: float,
    due_ns: int | None,
    release_ns: int | None,
    fate: str,
) -> TruthRecord:
    lateness = None if release_ns is None or due_ns is None else release_ns - due_ns
    return TruthRecord(key, direction, seq, n, copy, size, arrival_ns, planned_delay_s, due_ns, release_ns, lateness, fate)
