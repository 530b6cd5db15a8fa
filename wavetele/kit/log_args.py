"""``-v/--verbose`` and ``-q/--quiet`` for every command: light (argparse only), so ``--help`` stays fast.

Both count and cancel out: ``verbosity = verbose − quiet``. What reaches stderr:

| verbosity | flags | stderr shows |
|---|---|---|
| ≥ 1 | ``-v`` | debug and up |
| 0 | (none) | info and up (today's lines) |
| −1 | ``-q`` | warnings and errors (and no progress or status line where a command has one) |
| ≤ −2 | ``-qq`` | errors only |

A process on a session also publishes its records on ``log/<role>`` for the recording and the
live view at info and up whatever ``-q`` says (debug too with ``-v``): quieting the terminal does
not thin the record (``wavetele.kit.logs``).
"""

from __future__ import annotations

import argparse
import logging

__all__ = ["add_verbosity_args", "console_level", "ensure_verbosity_args", "verbosity"]


def add_verbosity_args(p: argparse.ArgumentParser, quiet_help: str = "") -> None:
    """``-v/--verbose`` and ``-q/--quiet`` (both repeatable); ``quiet_help`` says what else ``-q`` silences here."""
    p.add_argument("-v", "--verbose", action="count", default=0, help="more on stderr: -v adds debug records")
    extra = f"; {quiet_help}" if quiet_help else ""
    p.add_argument(
        "-q", "--quiet", action="count", default=0, help=f"less on stderr: -q warnings and errors only, -qq errors only{extra}"
    )


def ensure_verbosity_args(p: argparse.ArgumentParser) -> None:
    """Add the pair to a command that did not declare them itself (the CLI calls this on every leaf command)."""
    if "--verbose" not in p._option_string_actions and "--quiet" not in p._option_string_actions:
        add_verbosity_args(p)
    elif "--verbose" not in p._option_string_actions:
        p.add_argument("-v", "--verbose", action="count", default=0, help="more on stderr: -v adds debug records")


def verbosity(args: argparse.Namespace) -> int:
    """``verbose − quiet`` (0 when a command has neither, e.g. a test's own Namespace)."""
    return int(getattr(args, "verbose", 0) or 0) - int(getattr(args, "quiet", 0) or 0)


def console_level(v: int) -> int:
    """The stderr level for a verbosity (see the module table)."""
    return logging.DEBUG if v >= 1 else logging.INFO if v == 0 else logging.WARNING if v == -1 else logging.ERROR
