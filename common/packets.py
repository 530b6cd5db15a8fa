"""The wave packet, its strict msgpack codec, and the sequence gate every receiver runs.

Decoding never raises: every malformed, foreign, replayed or stale packet comes back as a
drop *reason* that the caller counts. The gate keeps a sliding window of seen sequence
numbers per sender incarnation so duplicates and replays do nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgpack
import numpy as np
from wavetele.common.keys import BACKWARD, FORWARD
from wavetele.common.waves import Vec

__all__ = [
    "DROP_REASONS",
    "FLAG_FADING",
    "FLAG_HOLD",
    "M2S",
    "MAX_PACKET_BYTES",
    "PROTOCOL_VERSION",
    "S2M",
    "DecodeResult",
    "SequenceGate",
    "WavePacket",
    "decode",
    "encode",
]

PROTOCOL_VERSION = 1
M2S = FORWARD.code  # master → slave
S2M = BACKWARD.code  # slave → master
FLAG_HOLD = 1  # sender is holding safely (its peer looks lost)
FLAG_FADING = 2  # sender is fading its output after a link loss
MAX_PACKET_BYTES = 2048
MAX_DOF = 16
_U64 = 2**64
_KEYS = frozenset(("v", "sid", "dir", "inc", "seq", "tick", "t", "w", "W", "ew", "ei", "eo", "f"))

DROP_REASONS = (
    "too-large",
    "not-msgpack",
    "not-a-map",
    "missing-field",
    "unknown-field",
    "bad-type",
    "bad-length",
    "non-finite",
    "out-of-range",
    "version",
    "session",
    "direction",
    "replayed",
    "unconfirmed",
    "duplicate",
    "stale",
    "ahead",
)


@dataclass(slots=True)
class WavePacket:
    """One tick of one direction: the transmitted variable ``w`` and its integral ``W``.

    In wave modes ``w`` is the wave (u_m forward, v_s backward); in the power mode it is the
    velocity (forward) or force (backward). ``W = Σ w·dt`` lets a receiver recover what lost,
    skipped or held packets did not deliver. Energies are the sender's cumulative totals.
    """

    session: str
    direction: int
    incarnation: int
    seq: int
    tick: int
    send_ns: int
    w: Vec
    W: Vec
    e_wave: float = 0.0  # Σ ½w² dt sent (J)
    e_in: float = 0.0  # energy into the channel at the sender's port (J)
    e_out: float = 0.0  # energy out of the channel at the sender's port (J)
    flags: int = 0


def _as_list(x: Vec) -> list[float]:
    return [x] if isinstance(x, float) else [float(v) for v in x]


def encode(p: WavePacket) -> bytes:
    """The msgpack bytes of a packet (a map with short keys; see README's wire table)."""
    return msgpack.packb(
        {
            "v": PROTOCOL_VERSION,
            "sid": p.session,
            "dir": p.direction,
            "inc": p.incarnation,
            "seq": p.seq,
            "tick": p.tick,
            "t": p.send_ns,
            "w": _as_list(p.w),
            "W": _as_list(p.W),
            "ew": float(p.e_wave),
            "ei": float(p.e_in),
            "eo": float(p.e_out),
            "f": p.flags,
        },
        use_bin_type=True,
    )


@dataclass(frozen=True, slots=True)
class DecodeResult:
    packet: WavePacket | None
    reason: str = ""  # empty when ``packet`` is set


def _drop(reason: str) -> DecodeResult:
    return DecodeResult(None, reason)


def _number(x: object) -> bool:
    t = type(x)
    return t is float or t is int


def _vector(x: object, dof: int) -> Vec | str:
    if type(x) is not list:
        return "bad-type"
    if len(x) != dof:
        return "bad-length"
    for v in x:
        if not _number(v):
            return "bad-type"
        if not -1e12 <= v <= 1e12:  # also false for NaN
            return "non-finite" if not math.isfinite(v) else "out-of-range"
    return float(x[0]) if dof == 1 else np.array(x, dtype=float)


def decode(data: bytes, *, session: str, direction: int, dof: int) -> DecodeResult:
    """Strictly decode one packet for this session, direction and DOF count; never raises."""
    if len(data) > MAX_PACKET_BYTES:
        return _drop("too-large")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, max_array_len=MAX_DOF, max_map_len=32, max_str_len=256)
    except Exception:  # msgpack raises many types for bad input; all mean the same here
        return _drop("not-msgpack")
    if type(obj) is not dict:
        return _drop("not-a-map")
    if len(obj) != len(_KEYS) or not _KEYS.issuperset(obj):
        if obj.get("v", PROTOCOL_VERSION) != PROTOCOL_VERSION:
            return _drop("version")
        return _drop("missing-field" if not _KEYS.issubset(obj) else "unknown-field")
    v, sid, d, inc, seq, tick, t, f = obj["v"], obj["sid"], obj["dir"], obj["inc"], obj["seq"], obj["tick"], obj["t"], obj["f"]
    if (
        type(v) is not int
        or type(d) is not int
        or type(inc) is not int
        or type(seq) is not int
        or type(tick) is not int
        or type(t) is not int
        or type(f) is not int
    ):
        return _drop("bad-type")
    if v != PROTOCOL_VERSION:
        return _drop("version")
    if type(sid) is not str:
        return _drop("bad-type")
    if sid != session:
        return _drop("session")
    if d != direction:
        return _drop("direction")
    if not (0 <= inc < _U64 and 0 <= seq < _U64 and 0 <= tick < _U64 and 0 <= t < _U64 and 0 <= f < _U64):
        return _drop("out-of-range")
    ew, ei, eo = obj["ew"], obj["ei"], obj["eo"]
    if not (_number(ew) and _number(ei) and _number(eo)):
        return _drop("bad-type")
    if not (math.isfinite(ew) and math.isfinite(ei) and math.isfinite(eo)):
        return _drop("non-finite")
    w = _vector(obj["w"], dof)
    if type(w) is str:
        return _drop(w)
    big_w = _vector(obj["W"], dof)
    if type(big_w) is str:
        return _drop(big_w)
    return DecodeResult(WavePacket(sid, d, inc, seq, tick, t, w, big_w, float(ew), float(ei), float(eo), f))


MAX_NS_PER_SEQ = 1_000_000_000  # a sender's clock advances at most this much per sequence step


@dataclass
class SequenceGate:
    """Admits each sequence number of a sender incarnation at most once, within a window.

    ``window`` sequence numbers behind the newest are remembered (older ones are *stale*).
    Two things need confirmation by a second, consistent packet (sequence and send time
    both moving forward plausibly): a jump more than ``max_ahead`` beyond the newest
    (*ahead* until confirmed) and a new sender incarnation, i.e. a restarted peer
    (*unconfirmed*). So one forged or corrupted packet can neither push the window past the
    real sender nor take the stream over, while a genuine gap (a blackout that dropped
    everything) or restart costs one packet. A new incarnation must also be sent later
    than anything accepted before (else *replayed*); that threshold only advances with send
    times consistent with the sequence, so one far-future timestamp cannot lock restarts out.
    Returns ``"newest"`` or ``"late"`` (accepted, but older than the newest) or a drop reason.
    """

    window: int = 4096
    max_ahead: int = 256
    incarnation: int | None = None
    newest: int = -1
    last_send_ns: int = -1
    counts: dict[str, int] = field(default_factory=dict)
    _seen: list[int] = field(init=False, repr=False)
    _candidate: tuple[int, int, int] | None = field(default=None, init=False, repr=False)
    _anchor: tuple[int, int] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._seen = [-1] * self.window

    def admit(self, p: WavePacket) -> str:
        seq = p.seq
        if p.incarnation != self.incarnation:
            if self.incarnation is not None:
                if p.send_ns <= self.last_send_ns:
                    return self._count("replayed")
                if not self._confirmed(p):
                    return self._count("unconfirmed")
            self.incarnation = p.incarnation
            self._seen = [-1] * self.window
            self.newest = seq - 1
        newest = self.newest
        if seq > newest + self.max_ahead and newest >= 0:
            if not self._confirmed(p):
                return self._count("ahead")
        elif seq <= newest - self.window:
            return self._count("stale")
        slot = seq % self.window
        if self._seen[slot] == seq:
            return self._count("duplicate")
        self._seen[slot] = seq
        if seq <= newest:
            return self._count("late")
        self.newest = seq
        # the replay threshold advances only with send times consistent with the sequence
        a, send_ns = self._anchor, p.send_ns
        if a is None or self._plausible(a[0], a[1], seq, send_ns):
            if a is not None and send_ns > self.last_send_ns:
                self.last_send_ns = send_ns
            self._anchor = (seq, send_ns)
        return self._count("newest")

    def _plausible(self, seq0: int, t0: int, seq: int, t: int) -> bool:
        return seq0 < seq and t0 < t <= t0 + (seq - seq0) * MAX_NS_PER_SEQ

    def _confirmed(self, p: WavePacket) -> bool:
        c = self._candidate
        if (
            c is not None
            and c[0] == p.incarnation
            and p.seq <= c[1] + self.max_ahead
            and self._plausible(c[1], c[2], p.seq, p.send_ns)
        ):
            self._candidate = None
            self._anchor = (c[1], c[2])
            return True
        self._candidate = (p.incarnation, p.seq, p.send_ns)
        return False

    def _count(self, verdict: str) -> str:
        counts = self.counts
        counts[verdict] = counts.get(verdict, 0) + 1
        return verdict
