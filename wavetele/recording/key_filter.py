"""Which keys ``wavetele record`` subscribes to and stores: ``--include`` / ``--exclude`` key expressions.

Zenoh hands a sample to every subscriber whose key expression covers it, so two overlapping
includes (``state/*`` and ``*/master``) would store ``state/master`` twice. Each sample is
therefore stored only through the first subscription that covers its key, and only if no
exclude covers it; the answer is cached per key (a session has a few dozen keys), so a sample
costs one dictionary look-up.
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh

from wavetele.common.config import ConfigError
from wavetele.common.keys import ROOT

__all__ = ["NOT_STORED", "KeyFilter", "session_key_expr"]

NOT_STORED = -1


def session_key_expr(text: str, session: str, flag: str) -> str:
    """``text`` below ``wavetele/<session>/`` (as is if it starts with ``wavetele/``), checked by Zenoh."""
    key = text.strip()
    full = key if key.startswith(f"{ROOT}/") else f"{ROOT}/{session}/{key}"
    try:
        return str(zenoh.KeyExpr(full))
    except Exception as exc:  # zenoh.ZError: empty chunks, leading or trailing slashes, misplaced wildcards
        reason = str(exc).split(" at ", 1)[0]
        raise ConfigError(flag, text, f"not a Zenoh key expression ({reason}); e.g. state/* or netem/**") from None


class KeyFilter:
    """The subscriptions of a recorder and, per key, which one of them stores its samples."""

    def __init__(self, subscriptions: Sequence[str], exclude: Sequence[str] = (), *, explicit: bool = False):
        self.subscriptions = tuple(subscriptions)  # what is declared, in order
        self.exclude = tuple(exclude)
        self.explicit = explicit  # the subscriptions are the user's --include (they decide about alive/* too)
        self._subs = [zenoh.KeyExpr(k) for k in self.subscriptions]
        self._ex = [zenoh.KeyExpr(k) for k in self.exclude]
        self._owner: dict[str, int] = {}
        self._alive: dict[str, bool] = {}

    def owner(self, topic: str) -> int:
        """Index of the subscription that stores ``topic``'s samples, or ``NOT_STORED``."""
        found = self._owner.get(topic)
        if found is None:
            key = zenoh.KeyExpr(topic)
            found = NOT_STORED
            if not any(x.includes(key) for x in self._ex):
                found = next((i for i, s in enumerate(self._subs) if s.includes(key)), NOT_STORED)
            self._owner[topic] = found
        return found

    def covers(self, key_expr: str) -> bool:
        """Whether every key of ``key_expr`` reaches the recorder through one of the subscriptions."""
        k = zenoh.KeyExpr(key_expr)
        return any(s.includes(k) for s in self._subs)

    def keeps_alive(self, topic: str) -> bool:
        """Whether a liveliness change of ``topic`` (``alive/<role>``) is stored: always, unless excluded
        or left out by explicit includes."""
        kept = self._alive.get(topic)
        if kept is None:
            key = zenoh.KeyExpr(topic)
            kept = not any(x.includes(key) for x in self._ex) and (not self.explicit or any(s.includes(key) for s in self._subs))
            self._alive[topic] = kept
        return kept
