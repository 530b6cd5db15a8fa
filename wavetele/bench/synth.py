"""A synthetic session: the samples a live run publishes for the recorder, made by the real stations and link model.

Master and slave are the same station objects the processes step (``wavetele.master.station``,
``wavetele.slave.station``), the network is ``LinkModel`` (as netem uses it), and every sample
carries the bytes the processes would publish for the recording (the stations' batches of telemetry rows and sent packets, netem's
batches of truth rows, meta, netem's state) at the wall-clock time it would be published. It is deterministic for a scenario, seed and t0,
so several publisher processes can each publish their own role's share of one session
(``python -m wavetele.bench.synth``) and a test can compare what they published with what
the recorder wrote. :func:`write_mcap` writes it straight to a file with the recorder's own writer.
"""

from __future__ import annotations

import argparse
import hashlib
import heapq
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np

from wavetele import __version__
from wavetele.common.batch import pack_batch
from wavetele.common.keys import SessionKeys
from wavetele.common.network.link import LinkModel
from wavetele.common.packets import WavePacket, encode
from wavetele.common.scenario import Scenario, scenario_from_dict
from wavetele.common.station import expand_fields
from wavetele.common.telemetry import telemetry_names
from wavetele.kit.tomlout import dumps
from wavetele.master.station import MasterStation
from wavetele.netem.core import TRUTH_FIELDS
from wavetele.recording.layout import McapSink, kind_of
from wavetele.recording.recorder import RecordConfig, Recorder
from wavetele.slave.station import SlaveStation

__all__ = ["ROLE_KEYS", "SynthSample", "digest", "synthetic_samples", "synthetic_scenario", "write_mcap"]

HOP_NS = 150_000  # one Zenoh hop on 127.0.0.1 (median measured about 133 µs)
NETEM_LATENESS_NS = 40_000  # how late netem's release thread typically runs
BATCH_TICKS = 20  # a batch every 20 ms, as the processes' outboxes publish them
ROLE_KEYS = {
    "master": ("state/master", "meta/master"),
    "slave": ("state/slave", "meta/slave"),
    "netem": ("netem/truth", "netem/state", "meta/netem"),
}


@dataclass(frozen=True, order=True)
class SynthSample:
    t_ns: int  # when it is published
    key: str
    payload: bytes


def synthetic_scenario(
    duration_s: float = 3.0, *, delay_s: float = 0.05, step_to_s: float = 0.15, loss: float = 0.01, jitter_s: float = 0.002
) -> Scenario:
    """A short scenario with a delay step, jitter and loss in both directions: every statistic has something to count."""
    link = {
        "delay": {"kind": "step", "before_s": delay_s, "after_s": step_to_s, "at_s": duration_s / 2},
        "jitter": {"kind": "uniform", "jitter_s": jitter_s},
        "loss": {"kind": "bernoulli", "p": loss},
    }
    return scenario_from_dict(
        {
            "run": {"name": "synthetic", "duration_s": duration_s},
            "operator": {"reference": {"kind": "square", "period_s": 1.0, "start_s": 0.2}},
            "identification": {"window_s": 0.5, "lag_max_s": 0.5, "decimation": 2, "gate_s": 0.2},
            "network": {"seed": 7, "forward": link, "backward": link},
        },
        source="synthetic",
    )


class _Net:
    """One direction through the link model: netem's recv/truth samples and the arrivals at the far station."""

    def __init__(self, sc: Scenario, keys: SessionKeys, direction: str, t0_ns: int):
        name = "m2s" if direction == "forward" else "s2m"
        cfg = sc.network.forward if direction == "forward" else sc.network.backward
        self.model = LinkModel(cfg, seed=sc.network.seed or sc.run.seed, direction=direction)
        self.name = name
        self.direction = direction
        self.sent_key = keys.sent(name)
        self.t0_ns = t0_ns
        self.arrivals: list[tuple[int, int, WavePacket]] = []  # heap of (time at the station, order, packet)
        self.order = 0

    def admit(self, p: WavePacket, data: bytes, arrival_ns: int, truth: list[tuple[int, list]]) -> None:
        """Decide each copy's fate; its truth row joins ``truth`` (with the time netem books it)."""
        for d in self.model.admit((arrival_ns - self.t0_ns) / 1e9, len(data)):
            due = release = late = None
            at = arrival_ns
            if d.delivered:
                due = self.t0_ns + round(d.due_s * 1e9)
                at = release = due + NETEM_LATENESS_NS
                late = release - due
                self.order += 1
                heapq.heappush(self.arrivals, (at + HOP_NS, self.order, p))
            row = dict(
                key=self.sent_key,
                dir=self.direction,
                seq=p.seq,
                n=p.seq,
                copy=d.copy,
                size=len(data),
                arrival_ns=arrival_ns,
                planned_delay_s=d.planned_delay_s,
                due_ns=due,
                release_ns=release,
                lateness_ns=late,
                fate=d.fate,
            )
            heapq.heappush(truth, (at, [row[f] for f in TRUTH_FIELDS]))

    def arrived(self, now_ns: int) -> tuple[list[WavePacket], list[int]]:
        packets, times = [], []
        while self.arrivals and self.arrivals[0][0] <= now_ns:
            t, _, p = heapq.heappop(self.arrivals)
            packets.append(p)
            times.append(t)
        return packets, times


def synthetic_samples(sc: Scenario, *, session: str, t0_ns: int, seed: int = 0) -> Iterator[SynthSample]:
    """Every sample of the run in publication order (ties broken by key)."""
    keys = SessionKeys(session)
    rng = np.random.default_rng(seed)
    dt_ns = round(sc.dt * 1e9)
    master = MasterStation(sc, session=session, incarnation=1001, t0_ns=t0_ns)
    slave = SlaveStation(sc, session=session, incarnation=2002, t0_ns=t0_ns)
    fwd, bwd = _Net(sc, keys, "forward", t0_ns), _Net(sc, keys, "backward", t0_ns)
    toml_text = dumps(sc.to_dict())
    meta = {"session": session, "host": socket.gethostname(), "pid": os.getpid(), "version": __version__, "start_ns": t0_ns}
    station_meta = {
        **meta,
        "rate_hz": sc.run.rate_hz,
        "mode": sc.control.mode,
        "scenario_name": sc.run.name,
        "scenario_toml": toml_text,
        "clock_offset_ns": 0,
    }
    netem_meta = {**meta, "role": "netem", "seed": sc.network.seed, "config_hash": sc.network.config_hash()}
    pending: list[SynthSample] = []  # heap of future samples
    every = max(1, round(sc.run.rate_hz))
    names = telemetry_names(expand_fields(master.fields, sc.run.dof)), telemetry_names(expand_fields(slave.fields, sc.run.dof))
    batches = {"master": _Batcher(keys.state("master"), names[0]), "slave": _Batcher(keys.state("slave"), names[1])}
    truth_rows: list[tuple[int, list]] = []  # heap of (booked at, truth row)
    truth_out = _Batcher(keys.truth, TRUTH_FIELDS)
    for j in range(sc.n_ticks):
        tick_ns = t0_ns + j * dt_ns
        late = rng.exponential(20_000, 2).astype(int) + 2_000  # each loop wakes a little late
        now = tick_ns + int(late.min())
        while pending and pending[0].t_ns <= now:
            yield heapq.heappop(pending)
        out: list[SynthSample] = []
        for station, net_in, net_out, role, wake in ((master, bwd, fwd, "master", late[0]), (slave, fwd, bwd, "slave", late[1])):
            t = tick_ns + int(wake)
            packets, rx = net_in.arrived(t)
            p = station.step(j, packets, rx_ns=rx, send_ns=t)
            data = encode(p)
            net_out.admit(p, data, t + HOP_NS, truth_rows)
            body_us = float(rng.gamma(4.0, 8.0))
            batch = batches[role]
            batch.rows.append((j, t, (t - tick_ns) / 1e3, body_us, len(packets), 1, 0, 0, *station.telemetry()))
            batch.sent.append(data)
            if j % BATCH_TICKS == BATCH_TICKS - 1:
                out.append(batch.sample(t + 1000))
            if j % every == 0:
                m = {**station_meta, "role": role, "incarnation": station.incarnation, "tick": j}
                out.append(SynthSample(t + 2000, keys.meta(role), msgpack.packb(m)))
        while truth_rows and truth_rows[0][0] <= now:
            truth_out.rows.append(heapq.heappop(truth_rows)[1])
        if j % BATCH_TICKS == BATCH_TICKS - 1 and truth_out.rows:
            out.append(truth_out.sample(now + 3000))
        if j % every == 0:
            out.append(SynthSample(now + 3000, keys.meta("netem"), msgpack.packb(netem_meta)))
            stats = {"forward": dict(fwd.model.stats.fates), "backward": dict(bwd.model.stats.fates), "t_ns": now + 3000}
            out.append(SynthSample(now + 3000, keys.netem_state, msgpack.packb(stats)))
        for s in out:
            heapq.heappush(pending, s)
    end = t0_ns + sc.n_ticks * dt_ns
    for b in (*batches.values(), truth_out):  # what the outboxes hand over at the stop
        if b.rows:
            heapq.heappush(pending, b.sample(end))
    while pending and pending[0].t_ns <= end:
        yield heapq.heappop(pending)


class _Batcher:
    """One stream's rows (and sent packets) gathering until the next batch."""

    def __init__(self, key: str, names: tuple[str, ...]):
        self.key, self.names = key, names
        self.rows: list = []
        self.sent: list[bytes] = []
        self.seq = self.first = 0

    def sample(self, t_ns: int) -> SynthSample:
        data = pack_batch(
            self.seq, self.first, self.names, self.rows, self.sent if self.key.endswith(("/master", "/slave")) else None
        )
        self.seq, self.first = self.seq + 1, self.first + len(self.rows)
        self.rows, self.sent = [], []
        return SynthSample(t_ns, self.key, data)


def write_mcap(
    path: Path, sc: Scenario, *, session: str = "synth", t0_ns: int = 1_700_000_000_000_000_000, recorder_hop_ns: int = HOP_NS
) -> dict[str, int]:
    """The session written by the recorder's own writer, as received one hop after publication; returns messages per key."""
    rec = Recorder(RecordConfig(out=path, session=session), McapSink.create(path))
    for s in synthetic_samples(sc, session=session, t0_ns=t0_ns):
        rec.write(s.key, s.t_ns + recorder_hop_ns, s.payload)
    counts = dict(rec.sink.counts)
    rec.finish("synthetic")
    return counts


def _publish(args: argparse.Namespace) -> int:
    """Publish one role's share of a synthetic session over Zenoh in real time; report counts and digests."""
    from wavetele.kit.pacing import Pacer, SystemClock
    from wavetele.kit.zenoh_session import declare_data_publisher, declare_record_publisher, open_session, zenoh_config

    sc = synthetic_scenario(args.duration)
    keys = SessionKeys(args.session)
    mine = [k for k in (f"{keys.base}/{rest}" for role in args.roles for rest in ROLE_KEYS[role])]
    report = {k: {"count": 0, "sha256": hashlib.sha256()} for k in mine}
    with open_session(zenoh_config(args)) as zs:
        tokens = [zs.liveliness().declare_token(keys.alive(role)) for role in args.roles]
        pubs = {
            k: (declare_record_publisher if kind_of(k) in ("state", "truth") else declare_data_publisher)(zs, k) for k in mine
        }
        deadline = time.monotonic() + args.wait_s
        while not all(p.matching_status for p in pubs.values()):
            if time.monotonic() > deadline:
                print("synth: no subscriber matched every key", file=sys.stderr)
                return 1
            time.sleep(0.005)
        pacer = Pacer(1, SystemClock())
        samples = synthetic_samples(sc, session=args.session, t0_ns=args.start_at_ns or time.time_ns() + 200_000_000)
        for s in samples:
            pub = pubs.get(s.key)
            if pub is None:
                continue
            pacer.wait_until(s.t_ns)
            pub.put(s.payload)
            r = report[s.key]
            r["count"] += 1
            r["sha256"].update(s.payload)
        for t in tokens:
            t.undeclare()
    out = {k: {"count": r["count"], "sha256": r["sha256"].hexdigest()} for k, r in report.items()}
    text = json.dumps(out, indent=1)
    if args.report:
        args.report.write_text(text, encoding="utf-8")
    else:
        print(text)
    return 0


def digest(payloads: Iterator[bytes]) -> str:
    """The sha256 of payloads in order, as the publisher reports it."""
    h = hashlib.sha256()
    for p in payloads:
        h.update(p)
    return h.hexdigest()


def main(argv: list[str] | None = None) -> int:
    from wavetele.kit.zenoh_args import add_zenoh_args

    p = argparse.ArgumentParser(prog="python -m wavetele.bench.synth", description=_publish.__doc__)
    p.add_argument("--roles", nargs="+", choices=tuple(ROLE_KEYS), default=list(ROLE_KEYS), help="whose keys to publish")
    p.add_argument("--duration", type=float, default=3.0, metavar="S", help="length of the session")
    p.add_argument("--start-at-ns", type=int, metavar="NS", help="wall-clock time of tick 0 (the same for every publisher)")
    p.add_argument("--wait-s", type=float, default=20.0, help="how long to wait for a subscriber on every key")
    p.add_argument("--report", type=Path, help="write counts and digests per key here (JSON)")
    p.add_argument("--listens-on-rendezvous", action="store_true", help="listen on the rendezvous endpoint (as the slave does)")
    pre, _ = p.parse_known_args(argv)
    add_zenoh_args(p, listens_on_rendezvous=pre.listens_on_rendezvous)
    return _publish(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
