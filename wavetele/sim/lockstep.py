"""Deterministic lockstep simulation: both stations and the network model in virtual time.

The stations are the same objects the real-time processes step; only the transport
differs: here a packet sent at tick j with applied delay D is delivered at tick
``max(j + 1, ⌈(j·Δt + D)/Δt⌉)`` (at least one tick, as a real loop would see it next
iteration). Same scenario → bit-identical series.
"""

from __future__ import annotations

import heapq
import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from wavetele.common.network.link import LinkModel
from wavetele.common.packets import WavePacket, encode
from wavetele.common.scenario import Scenario
from wavetele.common.station import expand_fields
from wavetele.master.station import MasterStation
from wavetele.slave.station import SlaveStation

__all__ = ["Series", "SimResult", "simulate"]

Series = dict[str, np.ndarray]


@dataclass
class SimResult:
    scenario: Scenario
    series: Series  # "master.x", "slave.tau_hat", "net.fwd_delay", … one value per tick
    packets: dict[str, dict[str, int]] = field(default_factory=dict)  # per direction: fate/verdict counts


class _Channel:
    """One direction: the impairment model decides, a queue releases at due ticks.

    Under ``fifo`` ordering every due time is non-decreasing (copies and rate limiting
    included), so a deque releases in order; ``free`` ordering needs a heap.
    """

    def __init__(self, model: LinkModel, dt: float):
        self.model = model
        self.dt = dt
        self.fifo = model.cfg.ordering == "fifo"
        self.queue: deque[tuple[int, int, WavePacket, float]] = deque()
        self.heap: list[tuple[int, int, WavePacket, float]] = []
        self.order = 0
        self.size = 0
        self.applied: dict[int, float] = {}  # seq → applied delay of packets delivered this tick

    def send(self, j: int, packet: WavePacket) -> None:
        if not self.size:
            self.size = len(encode(packet))
        t = j * self.dt
        for d in self.model.admit(t, self.size):
            if d.fate == "delivered":
                due = math.ceil(d.due_s / self.dt - 1e-9)
                self.order += 1
                item = (due if due > j else j + 1, self.order, packet, d.due_s - t)
                if self.fifo:
                    self.queue.append(item)
                else:
                    heapq.heappush(self.heap, item)

    def deliver(self, j: int) -> list[WavePacket]:
        out: list[WavePacket] = []
        applied = self.applied
        applied.clear()
        if self.fifo:
            q = self.queue
            while q and q[0][0] <= j:
                _, _, p, delay = q.popleft()
                out.append(p)
                applied[p.seq] = delay
        else:
            heap = self.heap
            while heap and heap[0][0] <= j:
                _, _, p, delay = heapq.heappop(heap)
                out.append(p)
                applied[p.seq] = delay
        return out


def _columns(prefix: str, names: tuple[str, ...], rows: list[bytes]) -> Series:
    """One series per field from rows of packed float64 (see ``simulate``)."""
    table = np.frombuffer(bytearray().join(rows), float).reshape(len(rows), len(names))
    return {f"{prefix}.{name}": table[:, i] for i, name in enumerate(names)}


def simulate(
    sc: Scenario,
    *,
    progress: Callable[[float], None] | None = None,
    stations: tuple[type[MasterStation], type[SlaveStation]] | None = None,
) -> SimResult:
    """Run the scenario to its end; returns every station field per tick plus the network truth.

    ``stations``: other master and slave classes to step (``wavetele bench`` measures variants)."""
    dt = sc.dt
    master_cls, slave_cls = (MasterStation, SlaveStation) if stations is None else stations
    master = master_cls(sc)
    slave = slave_cls(sc)
    net = sc.network
    seed = net.seed if net.seed else sc.run.seed
    fwd = _Channel(LinkModel(net.forward, seed=seed, direction="forward"), dt)
    bwd = _Channel(LinkModel(net.backward, seed=seed, direction="backward"), dt)
    n = sc.n_ticks
    # telemetry rows are packed as they come: cheaper than converting tuples at the end, and bytes
    # are not tracked by the garbage collector, which tens of thousands of kept tuples keep busy
    m_names, s_names = expand_fields(master.fields, sc.run.dof), expand_fields(slave.fields, sc.run.dof)
    pack_m, pack_s = struct.Struct(f"{len(m_names)}d").pack, struct.Struct(f"{len(s_names)}d").pack
    m_rows: list[bytes] = []
    s_rows: list[bytes] = []
    fwd_delay: list[float] = []
    bwd_delay: list[float] = []
    tau_f = tau_b = 0.0
    step_m, step_s = master.step, slave.step
    m_port, s_port, fwd_applied, bwd_applied = master.port, slave.port, fwd.applied, bwd.applied
    report_every = max(1, n // 100)
    for j in range(n):
        pm = step_m(j, bwd.deliver(j))
        ps = step_s(j, fwd.deliver(j))
        held = s_port.held
        if held is not None and held.seq in fwd_applied:
            tau_f = fwd_applied[held.seq]
        held = m_port.held
        if held is not None and held.seq in bwd_applied:
            tau_b = bwd_applied[held.seq]
        fwd_delay.append(tau_f)
        bwd_delay.append(tau_b)
        fwd.send(j, pm)
        bwd.send(j, ps)
        m_rows.append(pack_m(*master.telemetry()))
        s_rows.append(pack_s(*slave.telemetry()))
        if progress is not None and j % report_every == 0:
            progress(j / n)
    series = {**_columns("master", m_names, m_rows), **_columns("slave", s_names, s_rows)}
    series["net.fwd_delay"] = np.array(fwd_delay)
    series["net.bwd_delay"] = np.array(bwd_delay)
    packets = {
        name: {
            **dict(ch.model.stats.fates),
            "copies": ch.model.stats.copies,
            **{f"rx-{k}": v for k, v in port.gate.counts.items()},
        }
        for name, ch, port in (("forward", fwd, slave.port), ("backward", bwd, master.port))
    }
    return SimResult(sc, series, packets)
