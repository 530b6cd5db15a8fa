"""Independent, reproducible random streams: one per (seed, direction, impairment).

Each impairment draws from its own stream, a fixed number of values per packet, so turning
one impairment on or off never shifts the random numbers another one sees. Values are drawn
from numpy in blocks and handed out one by one, which is much cheaper per packet than a
numpy call and gives the same sequence whatever the block boundaries.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from enum import IntEnum

import numpy as np
from wavetele.common.keys import DIRECTIONS as ALL_DIRECTIONS

__all__ = ["DIRECTIONS", "Impairment", "direction_code", "generator", "normals", "profile_seed", "uniforms"]

DIRECTIONS = {d.link: d.stream for d in ALL_DIRECTIONS}

_BLOCK = 4096


class Impairment(IntEnum):
    """Stream identifiers; fixed forever, since changing one changes every seeded run."""

    DELAY = 1
    JITTER = 2
    LOSS = 3
    DUPLICATE = 4
    COPY_JITTER = 5
    BLACKOUT = 6


def direction_code(direction: str) -> int:
    """The stream code of ``"forward"`` (master → slave) or ``"backward"`` (slave → master)."""
    try:
        return DIRECTIONS[direction]
    except KeyError:
        raise ValueError(f"direction {direction!r} is not allowed; choose one of {', '.join(map(repr, DIRECTIONS))}") from None


def generator(seed: int, direction: str, impairment: Impairment) -> np.random.Generator:
    """The numpy generator of one impairment in one direction."""
    return np.random.default_rng([seed, direction_code(direction), int(impairment)])


def _chained(block: Callable[[], list[float]]) -> Iterator[float]:
    """Blocks one after another, value by value (chained iterators: next() is cheaper than on a generator)."""
    return itertools.chain.from_iterable(iter(block, None))


def uniforms(rng: np.random.Generator) -> Iterator[float]:
    """Endless uniform draws on [0, 1)."""
    return _chained(lambda: rng.random(_BLOCK).tolist())


def normals(rng: np.random.Generator) -> Iterator[float]:
    """Endless standard normal draws."""
    return _chained(lambda: rng.standard_normal(_BLOCK).tolist())


def profile_seed(seed: int, direction: str) -> int:
    """The integer seed handed to a delay profile's ``build`` (e.g. a random walk), per direction."""
    state = np.random.SeedSequence([seed, direction_code(direction), int(Impairment.DELAY)]).generate_state(1)
    return int(state[0])
