"""The impairment model of one link direction: decides each packet's fate and release time.

Pure and deterministic: no clocks, no I/O. The lockstep simulator calls it in virtual time;
the real-time netem proxy calls it on each arrival and releases the packet at ``due_s``.

Order of operations in :meth:`LinkModel.admit`, per packet:

1. expire the packets that left the link (due ≤ arrival) from the in-flight accounting;
2. blackout: arrival inside a window → fate ``blackout`` (policy drop), or held until the
   window's end (policy hold);
3. loss model, stepped for every packet → fate ``loss``;
4. trace loss (``trace_loss`` with a trace profile marking the arrival's sample lost) → ``trace-loss``;
5. duplication: a packet still alive gets one extra copy (``copy = 1``) with probability ``duplicate``;
6. for each copy: send time = arrival (held packets: the window's end);
   planned delay = max(0, T(send) + jitter) (the original takes the correlated jitter, a
   copy an independent draw of the same law); due = send + planned delay;
7. rate limit: due = max(due, link free) + (size + overhead)·8 / rate, the link is then free at due;
8. ordering ``fifo``: due = max(due, due of the last packet accepted), so nothing is overtaken;
9. queue limit: fate ``queue`` if the packets or bytes in flight would exceed their limit, or
   due − arrival exceeds ``queue_s``; otherwise the copy is ``delivered`` and counted in flight.

A dropped copy changes no state of steps 7–9. Every random stream is consumed by a fixed
amount per packet whatever happens to it, so impairments never shift each other's draws.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal

from wavetele.common.delay_profiles import DelayProfile, ProfileFn, Trace
from wavetele.common.network.blackouts import BlackoutSchedule
from wavetele.common.network.config import LinkConfig
from wavetele.common.network.jitter import Jitter
from wavetele.common.network.loss import LossProcess, loss_process
from wavetele.common.network.streams import Impairment, direction_code, generator, normals, profile_seed, uniforms

__all__ = ["FATES", "Decision", "Fate", "LinkModel", "LinkStats"]

Fate = Literal["delivered", "loss", "blackout", "queue", "trace-loss"]
FATES: tuple[Fate, ...] = ("delivered", "loss", "blackout", "queue", "trace-loss")


@dataclass(slots=True)
class Decision:
    """What happens to one copy of a packet (a slots class: made once per packet, it must be cheap).

    ``planned_delay_s`` is profile + jitter (nan for packets dropped before the delay step:
    blackout, loss, trace-loss); ``due_s`` is the release time, nan unless delivered.
    """

    copy: int
    fate: Fate
    planned_delay_s: float
    due_s: float

    @property
    def delivered(self) -> bool:
        return self.fate == "delivered"


@dataclass(slots=True)
class LinkStats:
    """Counters of one link.

    ``packets`` admitted, ``copies`` made by duplication, ``held`` packets delayed (not lost) by
    a hold blackout, ``fates`` decisions per fate (copies included). A packet counts as lost
    when none of its copies is delivered, whatever the reason; a burst is a run of consecutive
    lost packets.
    """

    packets: int = 0
    copies: int = 0
    held: int = 0
    fates: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FATES, 0))
    lost_packets: int = 0
    loss_bursts: int = 0
    longest_burst: int = 0

    @property
    def mean_burst_length(self) -> float:
        return self.lost_packets / self.loss_bursts if self.loss_bursts else math.nan


def _delay_fn(profile: DelayProfile, seed: int) -> Callable[[float], float]:
    """The profile as a scalar function: its float path where it has one (no dispatch per packet)."""
    fn = profile.build(seed)
    return fn.scalar if isinstance(fn, ProfileFn) else fn


def _loss_process(cfg: LinkConfig, draws: Iterator[float], previous: LossProcess | None) -> LossProcess | None:
    """The loss process, None without a loss model: then there is nothing to ask per packet."""
    return None if cfg.loss.kind == "none" else loss_process(cfg.loss, draws, previous)


def _blackout_schedule(cfg: LinkConfig, seed: int, direction: str) -> BlackoutSchedule | None:
    """The blackout schedule, None when it has no window: then there is nothing to ask per packet."""
    schedule = BlackoutSchedule(cfg.blackouts, seed=seed, direction=direction)
    return None if schedule.empty else schedule


def _no_offset(z: float) -> float:
    return 0.0


class _JitterProcess:
    """Gaussian-copula AR(1) jitter; the AR state ``z`` survives a change of law."""

    def __init__(self, z: float):
        self.z = z
        self.set_law(None)

    def set_law(self, law: Jitter | None) -> None:
        self.law = law
        self.rho = law.correlation if law is not None else 0.0
        self.innovation = math.sqrt(1.0 - self.rho**2)
        self.offset = law.offset_fn() if law is not None else _no_offset


class LinkModel:
    """One direction of the network: call :meth:`admit` for each packet, in arrival order."""

    # slots: more attributes than CPython keeps in a compact instance dict (30); with a full dict,
    # every ``self.method()`` call per packet takes the slow, unspecialised path
    __slots__ = (
        "_auto_packets",
        "_auto_s",
        "_blackouts",
        "_burst",
        "_byte_rate",
        "_copy_draws",
        "_delay",
        "_dup_draws",
        "_duplicate",
        "_fifo",
        "_hold",
        "_in_flight",
        "_in_flight_bytes",
        "_jitter",
        "_jitter_draws",
        "_last_arrival_s",
        "_last_due_s",
        "_limit_bytes",
        "_limit_packets",
        "_limit_s",
        "_link_free_s",
        "_loss",
        "_loss_draws",
        "_overhead_bytes",
        "_trace",
        "_trace_loss",
        "cfg",
        "direction",
        "seed",
        "stats",
    )

    def __init__(self, cfg: LinkConfig, *, seed: int, direction: str):
        direction_code(direction)
        self.seed = seed
        self.direction = direction
        self.stats = LinkStats()
        self._loss_draws = uniforms(generator(seed, direction, Impairment.LOSS))
        self._dup_draws = uniforms(generator(seed, direction, Impairment.DUPLICATE))
        self._jitter_draws = normals(generator(seed, direction, Impairment.JITTER))
        self._copy_draws = normals(generator(seed, direction, Impairment.COPY_JITTER))
        self._jitter = _JitterProcess(next(self._jitter_draws))
        self._loss = _loss_process(cfg, self._loss_draws, None)
        self._in_flight: deque[tuple[float, int]] | list[tuple[float, int]] = deque()  # (due_s, wire bytes), see _configure
        self._in_flight_bytes = 0
        self._link_free_s = -math.inf
        self._last_due_s = -math.inf
        self._last_arrival_s = -math.inf
        self._burst = 0
        self._auto_packets, self._auto_s = 0, 0.0
        self.cfg = cfg
        self._configure(cfg, None)

    def reconfigure(self, cfg: LinkConfig) -> None:
        """Change the configuration at run time, keeping random streams, loss and jitter state,
        in-flight packets and ordering; a new delay profile applies to packets admitted from now on."""
        old, self.cfg = self.cfg, cfg
        self._configure(cfg, old)

    def _configure(self, cfg: LinkConfig, old: LinkConfig | None) -> None:
        if old is None or cfg.delay != old.delay:
            self._delay = _delay_fn(cfg.delay, profile_seed(self.seed, self.direction))
            self._trace = cfg.delay.trace() if isinstance(cfg.delay, Trace) else None
        if old is None or cfg.blackouts != old.blackouts:
            self._blackouts = _blackout_schedule(cfg, self.seed, self.direction)
        if old is not None and cfg.loss != old.loss:
            self._loss = _loss_process(cfg, self._loss_draws, self._loss)
        self._jitter.set_law(cfg.jitter)
        # in flight, in due order: under fifo ordering dues never decrease, so a deque in admission
        # order is sorted (popleft is 4× cheaper than heappop); free ordering needs a heap
        self._fifo = cfg.ordering == "fifo"
        if self._fifo != isinstance(self._in_flight, deque):
            self._in_flight = deque(sorted(self._in_flight)) if self._fifo else list(self._in_flight)
        self._hold = cfg.blackouts.policy == "hold"
        self._duplicate = cfg.duplicate
        self._overhead_bytes = cfg.overhead_bytes
        self._trace_loss = self._trace if cfg.trace_loss else None
        self._byte_rate = cfg.rate_bps / 8.0
        # automatic limits never shrink: packets planned under an earlier, longer delay are still in flight
        auto = cfg.automatic_queue_limits()
        self._auto_packets = max(self._auto_packets, auto.packets)
        self._auto_s = max(self._auto_s, auto.seconds)
        self._limit_packets = cfg.queue_packets or self._auto_packets
        self._limit_bytes = cfg.queue_bytes
        self._limit_s = cfg.queue_s or self._auto_s

    def admit(self, arrival_s: float, size_bytes: int) -> list[Decision]:
        """Decide the fate and release time of a packet arriving at ``arrival_s`` (non-decreasing)."""
        if arrival_s < self._last_arrival_s:
            raise ValueError(f"arrival_s {arrival_s} is before the previous arrival {self._last_arrival_s}")
        self._last_arrival_s = arrival_s
        stats = self.stats
        stats.packets += 1
        in_flight = self._in_flight
        while in_flight and in_flight[0][0] <= arrival_s:
            self._in_flight_bytes -= in_flight.popleft()[1] if self._fifo else heapq.heappop(in_flight)[1]

        jitter = self._jitter
        jitter.z = jitter.rho * jitter.z + jitter.innovation * next(self._jitter_draws)
        lost = self._loss is not None and self._loss.lost()
        duplicated = next(self._dup_draws) < self._duplicate

        send_s = arrival_s
        fate: Fate | None = None
        window_end = None if self._blackouts is None else self._blackouts.end_if_inside(arrival_s)
        if window_end is not None:
            if self._hold:
                send_s = window_end
            else:
                fate = "blackout"
        if fate is None and lost:
            fate = "loss"
        if fate is None and self._trace_loss is not None and self._trace_loss.lost_at(arrival_s):
            fate = "trace-loss"

        if fate is not None:
            stats.fates[fate] += 1
            decisions = [Decision(0, fate, math.nan, math.nan)]
            delivered = False
        else:
            base = self._delay(send_s)
            wire = size_bytes + self._overhead_bytes
            delay = base + jitter.offset(jitter.z) if jitter.law is not None else base
            first = self._place(0, arrival_s, send_s, delay, wire)
            decisions = [first]
            delivered = first.fate == "delivered"
            if duplicated:
                stats.copies += 1
                offset = jitter.offset(next(self._copy_draws)) if jitter.law is not None else 0.0
                copy = self._place(1, arrival_s, send_s, base + offset, wire)
                decisions.append(copy)
                delivered = delivered or copy.fate == "delivered"
            if window_end is not None:
                stats.held += 1

        if delivered:
            self._burst = 0
        else:
            stats.lost_packets += 1
            stats.loss_bursts += self._burst == 0
            self._burst += 1
            stats.longest_burst = max(stats.longest_burst, self._burst)
        return decisions

    def _place(self, copy: int, arrival_s: float, send_s: float, delay_s: float, wire: int) -> Decision:
        """Steps 6–9 for one copy: due time, rate, ordering, queue limit; counts the copy's fate."""
        planned = delay_s if delay_s > 0.0 else 0.0
        due = send_s + planned
        if self._byte_rate:
            due = (due if due >= self._link_free_s else self._link_free_s) + wire / self._byte_rate
        last = self._last_due_s
        if due < last and self._fifo:
            due = last
        in_flight = self._in_flight
        if (
            len(in_flight) >= self._limit_packets
            or (self._limit_bytes and self._in_flight_bytes + wire > self._limit_bytes)
            or due - arrival_s > self._limit_s
        ):
            self.stats.fates["queue"] += 1
            return Decision(copy, "queue", planned, math.nan)
        if self._byte_rate:
            self._link_free_s = due
        if due > last:  # max() without max(): its call costs 0.2 µs in Python 3.11
            self._last_due_s = due
        if self._fifo:
            in_flight.append((due, wire))
        else:
            heapq.heappush(in_flight, (due, wire))
        self._in_flight_bytes += wire
        self.stats.fates["delivered"] += 1
        return Decision(copy, "delivered", planned, due)

    @property
    def in_flight(self) -> int:
        """Packets admitted and not yet due at the last arrival."""
        return len(self._in_flight)
