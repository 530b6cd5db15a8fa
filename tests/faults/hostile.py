"""Hostile wave packets by class, each with the one drop reason the receiver must count it under.

Shared by the property tests (pure decode + gate), the live injection test (a Zenoh client
firing them at a running slave) and the security tests (an allowed peer forging them). A
class is a function ``(template, rng) -> bytes`` where ``template`` is a genuine packet map
of the target stream (its session, direction, incarnation, newest seq and send time), so
the only thing wrong with each packet is the thing the class names.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import msgpack
from wavetele.common.packets import MAX_PACKET_BYTES, PROTOCOL_VERSION

__all__ = ["DECODE_CLASSES", "GATE_CLASSES", "forge", "pack"]

Template = dict
Forger = Callable[[Template, random.Random], bytes]


def pack(m: object) -> bytes:
    return msgpack.packb(m, use_bin_type=True)


def _with(template: Template, /, **changes) -> bytes:
    m = dict(template)
    m.update(changes)
    return pack(m)


def _without(t: Template, key: str) -> bytes:
    return pack({k: v for k, v in t.items() if k != key})


def _not_msgpack(t: Template, rng: random.Random) -> bytes:
    # 0xc1 is the one byte msgpack never uses: whatever follows, this cannot parse
    return b"\xc1" + rng.randbytes(rng.randrange(0, 64))


def _huge_array(t: Template, rng: random.Random) -> bytes:
    return _with(t, w=[0.0] * rng.randrange(17, 200))  # longer than any DOF count: refused while parsing


def _huge_map(t: Template, rng: random.Random) -> bytes:
    return pack({f"k{i}": i for i in range(rng.randrange(33, 100))})


def _too_large(t: Template, rng: random.Random) -> bytes:
    return b"\x00" * (MAX_PACKET_BYTES + 1 + rng.randrange(0, 4096))


def _not_a_map(t: Template, rng: random.Random) -> bytes:
    return pack(rng.choice([[1, 2, 3], 3.5, "wave", None, True, list(t.values())[:5]]))


def _bad_type(t: Template, rng: random.Random) -> bytes:
    key, value = rng.choice(
        [
            ("seq", "1"),
            ("seq", 1.0),
            ("tick", None),
            ("inc", True),
            ("t", [1]),
            ("w", "0.1"),
            ("W", {"a": 1}),
            ("ew", "x"),
            ("ei", False),
            ("sid", 5),
            ("f", 0.5),
            ("w", [True] * len(t["w"])),
            ("W", ["1"] * len(t["w"])),
        ]
    )
    return _with(t, **{key: value})


def _bad_length(t: Template, rng: random.Random) -> bytes:
    dof = len(t["w"])
    n = rng.choice([0, *range(dof + 1, 17)])
    return _with(t, **{rng.choice(["w", "W"]): [0.0] * n})


def _non_finite(t: Template, rng: random.Random) -> bytes:
    bad = rng.choice([math.nan, math.inf, -math.inf])
    key = rng.choice(["w", "W", "ew", "ei", "eo"])
    return _with(t, **{key: [bad] * len(t["w"]) if key in ("w", "W") else bad})


def _out_of_range(t: Template, rng: random.Random) -> bytes:
    key, value = rng.choice(
        [
            ("seq", -1),
            ("inc", -(2**63)),
            ("t", -5),
            ("tick", -1),
            ("f", -1),
            ("w", [1e13]),
            ("W", [-(2.0**64)]),
            ("w", [float(2**64 - 1)]),
        ]
    )
    if key in ("w", "W"):
        value = value * len(t["w"])
    return _with(t, **{key: value})


def _huge_int(t: Template, rng: random.Random) -> bytes:
    # the largest integers msgpack carries, where the decoder expects floats: beyond ±1e12
    return _with(t, w=[rng.choice([2**64 - 1, -(2**63)])] * len(t["w"]))


def _missing(t: Template, rng: random.Random) -> bytes:
    return _without(t, rng.choice(sorted(t)))


def _unknown(t: Template, rng: random.Random) -> bytes:
    return _with(t, **{rng.choice(["zz", "cmd", "admin", "x"]): 1})


def _version(t: Template, rng: random.Random) -> bytes:
    return _with(t, v=rng.choice([0, PROTOCOL_VERSION + 1, 255]))


def _session(t: Template, rng: random.Random) -> bytes:
    return _with(t, sid=rng.choice(["default", "other", t["sid"] + "x", "", "wavetele"]))


def _direction(t: Template, rng: random.Random) -> bytes:
    return _with(t, dir=rng.choice([1 - t["dir"], 2, 99]))


# decode-level classes: the decoder alone names the reason, whatever the gate's state
DECODE_CLASSES: dict[str, list[Forger]] = {
    "too-large": [_too_large],
    "not-msgpack": [_not_msgpack, _huge_array, _huge_map],
    "not-a-map": [_not_a_map],
    "missing-field": [_missing],
    "unknown-field": [_unknown],
    "bad-type": [_bad_type],
    "bad-length": [_bad_length],
    "non-finite": [_non_finite],
    "out-of-range": [_out_of_range, _huge_int],
    "version": [_version],
    "session": [_session],
    "direction": [_direction],
}


def _replay_recent(t: Template, rng: random.Random) -> bytes:
    """A genuine packet again, a little later (``t`` is a captured one inside the window)."""
    return pack(t)


def _unconfirmed(t: Template, rng: random.Random) -> bytes:
    """A new 'incarnation' sent later than anything seen: a restart, unless it is never confirmed
    (each forged one has its own incarnation, so no second consistent packet ever comes)."""
    # a second after the template: still later than the newest genuine packet when it arrives (a live template
    # may be tens of milliseconds old by then on a busy machine; an earlier time would make it *replayed*)
    return _with(t, inc=rng.getrandbits(62) | (1 << 62), seq=0, tick=0, t=t["t"] + 1_000_000_000)


def _replayed_incarnation(t: Template, rng: random.Random) -> bytes:
    """A recording of an earlier incarnation: another incarnation, sent before what was accepted."""
    return _with(t, inc=rng.getrandbits(62) | (1 << 62), t=max(0, t["t"] - 1_000_000_000))


# gate-level classes: they decode, and the sequence gate refuses them (template: the stream's state)
GATE_CLASSES: dict[str, Forger] = {
    "duplicate": _replay_recent,
    "unconfirmed": _unconfirmed,
    "replayed": _replayed_incarnation,
}


def forge(reason: str, template: Template, rng: random.Random) -> bytes:
    """One hostile packet that the receiver of ``template``'s stream must drop as ``reason``."""
    if reason in GATE_CLASSES:
        return GATE_CLASSES[reason](template, rng)
    return rng.choice(DECODE_CLASSES[reason])(template, rng)
