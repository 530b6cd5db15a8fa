"""Fuzzing target of the receive path: ``decode`` then ``SequenceGate.admit``, with invariants.

Two engines drive the same :func:`check_one`:

* **atheris** (coverage-guided, libFuzzer) when it is installed: ``python -m faults.fuzz_packets
  -max_total_time=60 [corpus_dir]`` from the repository root. atheris 3.1.0 is not on this machine's index; 3.0.0 builds here
  (gcc, no clang needed), but it is not a project dependency, so the default suite does not rely on it.
* a **structure-aware mutation fuzzer** (pure Python, seeded, time-bounded): valid packets of 1–4 DOF
  and every hostile class of ``faults.hostile`` are mutated at the msgpack level (a field set
  to an interesting value: NaN, ±inf, −0.0, 2⁶⁴−1, −2⁶³, huge strings, nested containers, bytes…)
  and at the byte level (flips, truncation, insertion, splicing two packets). ``python -m
  faults.fuzz_packets --seconds 600`` runs it longer than the test suite's 20 s.

Invariants: decode never raises and either names a known reason or returns a packet that is
entirely valid for this receiver (session, direction, DOF, every number finite and in range,
identical after a re-encode); the gate never raises, and accepts an (incarnation, seq) at most
once while that incarnation holds the gate.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time

import msgpack
import numpy as np
from wavetele.common.packets import DROP_REASONS, M2S, MAX_PACKET_BYTES, SequenceGate, WavePacket, decode, encode

__all__ = ["Target", "mutation_fuzz", "seed_corpus"]

SESSION = "fuzz"
_VERDICTS = frozenset(("newest", "late", *DROP_REASONS))
_INTERESTING = [
    math.nan,
    math.inf,
    -math.inf,
    -0.0,
    1e12,
    1e12 + 1,
    -1e12,
    5e-324,
    2**63,
    2**64 - 1,
    -(2**63),
    0,
    -1,
    True,
    None,
    "",
    "x" * 257,
    b"\x00" * 8,
    [],
    [[1.0]],
    {"a": 1},
    [0.0] * 17,
    SESSION,
    1,
]


class Target:
    """The receive path under test, and the invariants checked after every input."""

    def __init__(self) -> None:
        self.gates = {dof: SequenceGate() for dof in range(1, 5)}
        self.accepted: dict[int, tuple[int | None, set[int]]] = {}
        self.cases = 0

    def __call__(self, data: bytes) -> None:
        if not data:
            return
        dof, payload = data[0] % 4 + 1, data[1:]
        self.check_one(payload, dof)

    def check_one(self, payload: bytes, dof: int) -> None:
        self.cases += 1
        r = decode(payload, session=SESSION, direction=M2S, dof=dof)
        if r.packet is None:
            assert r.reason in DROP_REASONS, r.reason
            return
        p = r.packet
        assert r.reason == "" and len(payload) <= MAX_PACKET_BYTES
        assert p.session == SESSION and p.direction == M2S
        for name in ("incarnation", "seq", "tick", "send_ns", "flags"):
            v = getattr(p, name)
            assert type(v) is int and 0 <= v < 2**64, (name, v)
        w = np.atleast_1d(np.asarray(p.w, dtype=float))
        big_w = np.atleast_1d(np.asarray(p.W, dtype=float))
        assert w.shape == big_w.shape == (dof,)
        numbers = np.concatenate([w, big_w, [p.e_wave, p.e_in, p.e_out]])
        assert np.all(np.isfinite(numbers)) and np.all(np.abs(numbers[: 2 * dof]) <= 1e12)
        again = decode(encode(p), session=SESSION, direction=M2S, dof=dof).packet
        assert again is not None and _same(again, p)
        gate = self.gates[dof]
        before = gate.incarnation
        verdict = gate.admit(p)
        assert verdict in _VERDICTS, verdict
        inc, seen = self.accepted.get(dof, (None, set()))
        if gate.incarnation != inc or gate.incarnation != before:
            inc, seen = gate.incarnation, set()
        if verdict in ("newest", "late"):
            assert p.seq not in seen, f"seq {p.seq} of incarnation {p.incarnation} accepted twice"
            seen.add(p.seq)
        self.accepted[dof] = (inc, seen)


def _same(a: WavePacket, b: WavePacket) -> bool:
    return (
        (a.session, a.direction, a.incarnation, a.seq, a.tick, a.send_ns, a.flags, a.e_wave, a.e_in, a.e_out)
        == (
            b.session,
            b.direction,
            b.incarnation,
            b.seq,
            b.tick,
            b.send_ns,
            b.flags,
            b.e_wave,
            b.e_in,
            b.e_out,
        )
        and np.array_equal(np.asarray(a.w), np.asarray(b.w))
        and np.array_equal(np.asarray(a.W), np.asarray(b.W))
    )


def seed_corpus() -> list[bytes]:
    """Valid packets (1–4 DOF, a few streams) and one of every hostile class, each with its DOF byte in front."""
    from faults.hostile import DECODE_CLASSES, GATE_CLASSES, forge

    rng = random.Random(1)
    out = []
    for dof in range(1, 5):
        for seq in (0, 1, 2, 1000, 2**40):
            w = 0.5 if dof == 1 else np.linspace(-1, 1, dof)
            p = WavePacket(SESSION, M2S, 9, seq, seq, 10**18 + seq * 10**6, w, w, 0.1, 0.2, 0.3, 0)
            out.append(bytes([dof - 1]) + encode(p))
        template = msgpack.unpackb(out[-1][1:])
        for reason in [*DECODE_CLASSES, *GATE_CLASSES]:
            out.append(bytes([dof - 1]) + forge(reason, template, rng))
    return out


def _mutate_structure(payload: bytes, rng: random.Random) -> bytes | None:
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # not a map any more: leave it to the byte mutations
        return None
    if not isinstance(m, dict) or not m:
        return None
    for _ in range(rng.randrange(1, 4)):
        if not m:
            break
        key = rng.choice(list(m))
        choice = rng.random()
        if choice < 0.6:
            m[key] = rng.choice(_INTERESTING)
        elif choice < 0.75 and isinstance(m[key], list) and m[key]:
            m[key][rng.randrange(len(m[key]))] = rng.choice(_INTERESTING)
        elif choice < 0.85:
            del m[key]
        elif isinstance(m[key], int) and not isinstance(m[key], bool):
            m[key] = m[key] + rng.choice([-1, 1, 256, 257, 4096, -4096, 2**32])
        else:
            m[rng.choice(["zz", f"{key}_", ""])] = rng.choice(_INTERESTING)
    try:
        return msgpack.packb(m, use_bin_type=True)
    except (OverflowError, TypeError, ValueError):
        return None


def _mutate_bytes(payload: bytes, other: bytes, rng: random.Random) -> bytes:
    b = bytearray(payload)
    for _ in range(rng.randrange(1, 5)):
        op = rng.randrange(5)
        if op == 0 and b:
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1 and b:
            del b[rng.randrange(len(b)) :]
        elif op == 2:
            i = rng.randrange(len(b) + 1)
            b[i:i] = rng.randbytes(rng.randrange(1, 9))
        elif op == 3 and b:
            i = rng.randrange(len(b))
            b[i] = rng.choice([0x00, 0xC0, 0xC1, 0xC2, 0xCB, 0xCF, 0xD3, 0xDC, 0xDE, 0xFF, 0x7F, 0x80, 0x90, 0xA0])
        else:
            cut = rng.randrange(len(b) + 1)
            b = b[:cut] + other[rng.randrange(len(other) + 1) :]
    return bytes(b)


def mutation_fuzz(seconds: float, seed: int = 0, target: Target | None = None) -> Target:
    """Mutate the seed corpus for ``seconds``; interesting survivors (valid packets) join the corpus."""
    rng = random.Random(seed)
    target = target or Target()
    corpus = seed_corpus()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for _ in range(200):
            base = rng.choice(corpus)
            dof_byte, payload = base[:1], base[1:]
            new = _mutate_structure(payload, rng) if rng.random() < 0.5 else None
            if new is None:
                new = _mutate_bytes(payload, rng.choice(corpus)[1:], rng)
            target.check_one(new, dof_byte[0] % 4 + 1)
            if len(corpus) < 5000 and rng.random() < 0.01:
                corpus.append(dof_byte + new)
    return target


def _atheris_main(argv: list[str]) -> None:
    import atheris  # optional engine: imported only when asked for

    target = Target()
    atheris.instrument_func(decode)
    atheris.instrument_func(SequenceGate.admit)
    atheris.Setup(argv, target)
    atheris.Fuzz()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0, help="run the mutation fuzzer this long")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--write-corpus", metavar="DIR", help="write the seed corpus (one file per input) for atheris and exit")
    args = p.parse_args(argv)
    if args.write_corpus:
        from pathlib import Path

        d = Path(args.write_corpus)
        d.mkdir(parents=True, exist_ok=True)
        for i, data in enumerate(seed_corpus()):
            (d / f"seed-{i:03d}").write_bytes(data)
        return 0
    t = mutation_fuzz(args.seconds, args.seed)
    print(f"fuzz_packets: {t.cases} inputs in {args.seconds:g} s, no invariant broken")
    return 0


if __name__ == "__main__":
    if any(a.startswith("-max_total_time") or a.startswith("-runs") for a in sys.argv[1:]):
        _atheris_main(sys.argv)
    else:
        sys.exit(main())
