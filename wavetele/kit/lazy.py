"""A command's ``func`` that imports its implementation only when it runs.

The parsers of every ``wavetele`` command are built at start (``--help`` lists them all), so
they must not import what the commands run: ``set_defaults(func=LazyCommand("pkg.mod:main"))``
names the implementation instead, and the import happens on the call.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

__all__ = ["LazyCommand"]


class LazyCommand:
    def __init__(self, target: str):
        module, sep, name = target.partition(":")
        if not (module and sep and name):
            raise ValueError(f"expected 'module:function', got {target!r}")
        self.target = target

    def resolve(self) -> Callable[[argparse.Namespace], int]:
        """The implementation (imports its module)."""
        module, _, name = self.target.partition(":")
        return getattr(importlib.import_module(module), name)

    def __call__(self, args: argparse.Namespace) -> int:
        return self.resolve()(args)

    def __repr__(self) -> str:
        return f"LazyCommand({self.target!r})"
