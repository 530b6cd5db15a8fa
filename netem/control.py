"""Run-time control of a running proxy: partial JSON updates, and the client side of the queryable.

A GET on ``netem/control`` with no payload answers the active configuration as JSON; with a JSON
object it is a partial update merged into the active configuration (:func:`merge`), validated
as a whole, and answered with the new configuration, or refused with the validation error (the
running configuration then stays as it was).
"""

from __future__ import annotations

import copy
import json
import time
from typing import Any

import zenoh
from wavetele.common.config import ConfigError, load, to_dict
from wavetele.common.network import NetworkConfig

__all__ = ["apply_update", "get_config", "merge", "set_config"]

SOURCE = "update"


def merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """``update`` deep-merged into a copy of ``base``.

    Tables merge key by key, except that a table with a different ``kind`` replaces the old one
    whole (a delay profile's keys depend on its kind); ``null`` removes a key, so it takes its
    default again (``"jitter": null`` turns jitter off); any other value replaces.
    """
    out = copy.deepcopy(base)
    for key, value in update.items():
        old = out.get(key)
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(old, dict) and value.get("kind", old.get("kind")) == old.get("kind"):
            out[key] = merge(old, value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def apply_update(current: NetworkConfig, text: str | bytes) -> NetworkConfig:
    """The configuration after a partial JSON update; :class:`ConfigError` says what is wrong."""
    try:
        update = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(SOURCE, "", f"not valid JSON: {exc}") from None
    if not isinstance(update, dict):
        raise ConfigError(SOURCE, "", f'expected a JSON object such as {{"forward": {{...}}}}, got {update!r}')
    new = load(NetworkConfig, merge(to_dict(current), update), source=SOURCE)
    if new.seed != current.seed:
        raise ConfigError(SOURCE, "seed", f"cannot change while the proxy runs (it is {current.seed}); restart it with --seed")
    return new


def _ask(session: zenoh.Session, key: str, payload: str | None, timeout_s: float) -> dict[str, Any]:
    """One answer from the queryable, retried until ``timeout_s`` while no proxy answers (an
    update is idempotent, so a retry after a lost reply does no harm)."""
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError(f"no netem proxy answered on {key} within {timeout_s:g} s")
        for reply in session.get(key, payload=payload, timeout=min(1.0, remaining)):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
            raise ConfigError(key, "", reply.err.payload.to_bytes().decode("utf-8", "replace"))
        time.sleep(0.05)  # nobody matched yet (discovery in progress): ask again


def get_config(session: zenoh.Session, key: str, *, timeout_s: float = 5.0) -> dict[str, Any]:
    """The running proxy's configuration (as ``to_dict`` of its NetworkConfig)."""
    return _ask(session, key, None, timeout_s)


def set_config(session: zenoh.Session, key: str, update: dict[str, Any] | str, *, timeout_s: float = 5.0) -> dict[str, Any]:
    """Apply a partial update; returns the new configuration or raises :class:`ConfigError` with the refusal."""
    return _ask(session, key, update if isinstance(update, str) else json.dumps(update), timeout_s)
