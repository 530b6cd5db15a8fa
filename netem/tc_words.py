"""tc-netem's one-line impairment words, read into the ``[network]`` model the TOML configures.

Each clause (``delay 50ms 5ms 25%``, ``loss 1%``, …) becomes the fields of a link table, in
the TOML's own shape, and goes through the same loader (:func:`wavetele.common.config.load`),
so a one-liner and the equivalent TOML give the same ``NetworkConfig`` and the same errors
for out-of-range values. What maps to what (docs/netem.md has the table):

* ``delay TIME [JITTER [CORR%]] [distribution D]``: ``delay = constant TIME``; ``jitter`` of kind
  ``uniform`` (±JITTER, tc without a table) or D (``normal``, ``pareto``, ``paretonormal``: JITTER is
  the standard deviation, as with tc's tables), ``correlation = CORR`` (see ``common.network.jitter``:
  tc's correlation weighs the previous uniform draw, an AR(1) that narrows the law; here the same
  lag-1 weight drives a Gaussian copula that keeps the law). Without JITTER the jitter is removed.
* ``loss [random] P``: bernoulli; ``loss gemodel p [r [1-h [1-k]]]``: gilbert-elliott with tc's
  defaults (r = 1 − p, 1-h = 100 %, 1-k = 0); ``loss state p13 [p31 [p32 [p23 [p14]]]]``: 4-state
  with tc's defaults (p31 = 1 − p13, p32 = 0, p23 = 100 %, p14 = 0).
* ``duplicate P``, ``rate RATE [PACKETOVERHEAD]``, ``limit PACKETS``: ``duplicate``, ``rate_bps`` and
  ``overhead_bytes``, ``queue_packets``.

Refused, with the reason: correlations on loss and duplicate (the model has none), ``ecn``, rate
cells, ``reorder`` and ``corrupt`` (no such law here), and numbers without their unit.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from wavetele.common.config import ConfigError, load
from wavetele.common.network import LinkConfig, NetworkConfig
from wavetele.netem.impairment_args import IMPAIRMENT_FLAGS

__all__ = ["apply_impairment_args", "apply_words", "link_fields", "parse_percent", "parse_rate", "parse_time"]

_NUMBER = r"(\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_NUM_UNIT = re.compile(rf"^(?P<num>{_NUMBER})(?P<unit>[A-Za-zµ%]*)$")
# divisors to seconds (a division rounds once: 1.1ms is the same float as the TOML's 0.0011)
_TIME_UNITS = {
    **dict.fromkeys(("s", "sec", "secs"), 1.0),
    **dict.fromkeys(("ms", "msec", "msecs"), 1e3),
    **dict.fromkeys(("us", "usec", "usecs", "µs"), 1e6),
    **dict.fromkeys(("ns", "nsec", "nsecs"), 1e9),
}
# tc(8) RATES: SI prefixes are powers of 1000, IEC ones of 1024; "bps" is bytes per second
_RATE_UNITS = {
    "bit": 1.0,
    "kbit": 1e3,
    "mbit": 1e6,
    "gbit": 1e9,
    "tbit": 1e12,
    "kibit": 2.0**10,
    "mibit": 2.0**20,
    "gibit": 2.0**30,
    "tibit": 2.0**40,
    "bps": 8.0,
    "kbps": 8e3,
    "mbps": 8e6,
    "gbps": 8e9,
    "tbps": 8e12,
    "kibps": 8 * 2.0**10,
    "mibps": 8 * 2.0**20,
    "gibps": 8 * 2.0**30,
    "tibps": 8 * 2.0**40,
}
_DISTRIBUTIONS = ("uniform", "normal", "pareto", "paretonormal")

Fields = dict[str, Any]


class _Words:
    """The words of one clause, read left to right; errors name the clause as it was typed."""

    def __init__(self, flag: str, words: Sequence[str]):
        self.flag, self.words, self.i = flag, list(words), 0
        self.source = " ".join([flag, *self.words])

    def error(self, word: str, message: str) -> ConfigError:
        return ConfigError(self.source, word, message)

    def more(self) -> bool:
        return self.i < len(self.words)

    def peek(self) -> str | None:
        return self.words[self.i] if self.more() else None

    def take(self) -> str:
        word = self.words[self.i]
        self.i += 1
        return word

    def is_number(self) -> bool:
        """Whether the next word starts like a number (tc's NEXT_IS_NUMBER: optional parameters)."""
        word = self.peek()
        return word is not None and bool(re.match(r"^[\d.]", word))

    def done(self) -> None:
        if self.more():
            rest = " ".join(self.words[self.i :])
            raise self.error(rest, f"unexpected {rest!r} after {' '.join(self.words[: self.i])!r}")


def _split(word: str, what: str, w: _Words) -> tuple[float, str]:
    m = _NUM_UNIT.match(word)
    if not m:
        raise w.error(word, f"expected {what}, got {word!r}")
    return float(m["num"]), m["unit"]


def parse_time(word: str, w: _Words) -> float:
    """Seconds from a tc time (``50ms``, ``1.5s``, ``200us``); a bare number is refused (tc reads it as µs)."""
    value, unit = _split(word, "a time such as 50ms", w)
    if not unit:
        raise w.error(word, f"a time needs its unit: {word}ms, {word}s or {word}us (tc would read a bare number as µs)")
    divisor = _TIME_UNITS.get(unit.lower() if unit != "µs" else unit)
    if divisor is None:
        raise w.error(word, f"unknown time unit {unit!r}; use s, ms, us or ns")
    return value / divisor


def parse_percent(word: str, w: _Words) -> float:
    """A probability from a tc percentage (``1%``, ``0.5%``); a bare number is refused as ambiguous."""
    value, unit = _split(word, "a percentage such as 1%", w)
    if unit != "%":
        if not unit:
            raise w.error(word, f"write {word}%: tc reads a bare {word} as a percent, the TOML as a probability")
        raise w.error(word, f"expected a percentage such as 1%, got {word!r}")
    if value > 100:
        raise w.error(word, "a percentage must be between 0% and 100%")
    return value / 100.0


def parse_rate(word: str, w: _Words) -> float:
    """Bits per second from a tc rate (``1mbit``, ``100kbit``; ``bps`` is bytes per second, as in tc)."""
    value, unit = _split(word, "a rate such as 1mbit", w)
    if not unit:
        raise w.error(word, f"a rate needs its unit, e.g. {word}kbit or {word}mbit (bit/s; kbps, mbps are bytes/s as in tc)")
    scale = _RATE_UNITS.get(unit.lower())
    if scale is None:
        raise w.error(word, f"unknown rate unit {unit!r}; use bit, kbit, mbit, gbit (or kibit, …; bps, kbps, … for bytes/s)")
    return value * scale


def _refuse_correlation(w: _Words, what: str, hint: str) -> None:
    if w.more() and w.is_number():
        corr = w.take()
        if parse_percent(corr, w) > 0:
            raise w.error(corr, f"the model has no correlation for {what}{hint}")


def _delay(w: _Words) -> tuple[Fields, set[str]]:
    fields: Fields = {"delay": {"kind": "constant", "value_s": parse_time(w.take(), w)}}
    jitter: Fields | None = None
    if w.is_number():
        jitter = {"kind": "uniform", "jitter_s": parse_time(w.take(), w)}
        if w.is_number():
            jitter["correlation"] = parse_percent(w.take(), w)
    if w.peek() == "distribution":
        w.take()
        if not w.more():
            raise w.error("distribution", f"name one of {', '.join(_DISTRIBUTIONS)}")
        name = w.take()
        if name not in _DISTRIBUTIONS:
            raise w.error(
                name,
                f"distribution {name!r} is not one of {', '.join(_DISTRIBUTIONS)} (another law: a histogram jitter in TOML)",
            )
        if jitter is None:
            raise w.error(name, "a distribution needs a JITTER: delay TIME JITTER distribution NAME")
        jitter["kind"] = name
    w.done()
    if jitter is None:
        return fields, {"jitter"}
    return {**fields, "jitter": jitter}, set()


def _percents(w: _Words, names: Sequence[str]) -> list[float]:
    """Up to ``len(names)`` percentages, as long as the next word is a number (tc's optional parameters)."""
    out = [parse_percent(w.take(), w)]
    while len(out) < len(names) and w.is_number():
        out.append(parse_percent(w.take(), w))
    return out


def _loss(w: _Words) -> tuple[Fields, set[str]]:
    model = w.take() if w.peek() in ("random", "gemodel", "state", "ecn") else "random"
    if model == "ecn" or not w.more():
        raise w.error(model, "expected loss [random] P%, loss gemodel p [r [1-h [1-k]]] or loss state p13 [p31 …]")
    if model == "random":
        loss: Fields = {"kind": "bernoulli", "p": parse_percent(w.take(), w)}
        _refuse_correlation(w, "random loss", ": for bursts use --loss gemodel P R or --loss state …")
    elif model == "gemodel":
        p, *rest = _percents(w, ("p", "r", "1-h", "1-k"))
        r, loss_in_bad, loss_in_good = [*rest, *(1.0 - p, 1.0, 0.0)[len(rest) :]]
        loss = {"kind": "gilbert-elliott", "p": p, "r": r, "loss_in_bad": loss_in_bad, "loss_in_good": loss_in_good}
    else:
        p13, *rest = _percents(w, ("p13", "p31", "p32", "p23", "p14"))
        p31, p32, p23, p14 = [*rest, *(1.0 - p13, 0.0, 1.0, 0.0)[len(rest) :]]
        loss = {"kind": "4-state", "p13": p13, "p31": p31, "p32": p32, "p23": p23, "p14": p14}
    if w.peek() == "ecn":
        raise w.error("ecn", "refused: packets are opaque bytes here, there is nothing to mark")
    w.done()
    return {"loss": loss}, set()


def _duplicate(w: _Words) -> tuple[Fields, set[str]]:
    fields = {"duplicate": parse_percent(w.take(), w)}
    _refuse_correlation(w, "duplication", "")
    w.done()
    return fields, set()


def _rate(w: _Words) -> tuple[Fields, set[str]]:
    fields: Fields = {"rate_bps": parse_rate(w.take(), w)}
    if w.more() and re.match(r"^[-+]?\d+$", w.peek() or ""):
        fields["overhead_bytes"] = int(w.take())
    if w.more() and re.match(r"^[-+]?\d+$", w.peek() or ""):
        raise w.error(w.peek() or "", "refused: tc's CELLSIZE and CELLOVERHEAD (ATM-like cells) are not modelled")
    w.done()
    return fields, set()


def _limit(w: _Words) -> tuple[Fields, set[str]]:
    word = w.take()
    if not re.match(r"^\d+$", word):
        raise w.error(word, f"expected a number of packets, got {word!r}")
    w.done()
    return {"queue_packets": int(word)}, set()


def _ordering(w: _Words) -> tuple[Fields, set[str]]:
    return {"ordering": w.take()}, set()


def _refused(reason: str) -> Callable[[_Words], tuple[Fields, set[str]]]:
    def refuse(w: _Words) -> tuple[Fields, set[str]]:
        raise w.error("", f"refused: {reason}")

    return refuse


_CLAUSES: dict[str, Callable[[_Words], tuple[Fields, set[str]]]] = {
    "--delay": _delay,
    "--loss": _loss,
    "--duplicate": _duplicate,
    "--rate": _rate,
    "--limit": _limit,
    "--ordering": _ordering,
    "--reorder": _refused(
        "tc's reorder sends a share of the packets without the delay; this model has no such law "
        "(jitter with --ordering free reorders, as tc's jitter does)"
    ),
    "--corrupt": _refused("the link model never changes a packet's bytes (hostile payloads: tests/faults)"),
}


def link_fields(flag: str, words: Sequence[str]) -> tuple[LinkConfig, Fields, set[str]]:
    """One clause: the link table it writes (TOML shape), loaded and checked as the TOML is, and what it removes."""
    w = _Words(flag, words)
    if not w.words:
        raise w.error("", "needs a value")
    fields, cleared = _CLAUSES[flag](w)
    return load(LinkConfig, fields, source=w.source), fields, cleared


def apply_words(net: NetworkConfig, clauses: Sequence[tuple[str, Sequence[str]]], direction: str = "both") -> NetworkConfig:
    """``net`` with each clause's fields set on ``direction`` (``both``, ``forward``, ``backward``); the rest kept."""
    changes: dict[str, Any] = {}
    for flag, words in clauses:
        link, fields, cleared = link_fields(flag, words)
        changes.update({name: getattr(link, name) for name in fields})
        changes.update(dict.fromkeys(cleared))
    if not changes:
        return net
    names = ("forward", "backward") if direction == "both" else (direction,)
    return replace(net, **{d: replace(getattr(net, d), **changes) for d in names})


def clauses_of(args: argparse.Namespace) -> list[tuple[str, list[str]]]:
    """The impairment flags given on the command line, in their fixed order."""
    out = []
    for flag, dest in IMPAIRMENT_FLAGS.items():
        value = getattr(args, dest, None)
        if value is not None:
            out.append((flag, [value] if isinstance(value, str) else list(value)))
    return out


def apply_impairment_args(net: NetworkConfig, args: argparse.Namespace) -> NetworkConfig:
    """``net`` changed by the command line's one-line impairments (``impairment_args``)."""
    return apply_words(net, clauses_of(args), getattr(args, "tc_direction", "both"))
