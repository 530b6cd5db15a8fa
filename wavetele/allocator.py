"""glibc allocator settings for a process whose memory must stay flat for hours (the recorder).

Its samples are allocated on Zenoh's threads and freed on the writer's, and each chunk needs
megabyte buffers. glibc gives every thread its own arena (up to 8 per core) and keeps freed
pages: over 10-minute soaks the resident size climbed in steps while the Python heap stayed
flat (tracemalloc: 40.9 → 41.2 MiB from minute 2 to 8). Fewer arenas share freed memory between
threads, and a trim after each flush returns what is free. Elsewhere than glibc both are no-ops.

Python's own small-object allocator frees an arena only once every object in it is gone, and a
recorder's queue churns millions of small payloads past a few that live long: with it the recorder
still crept 0.5–1.0 MiB a minute (soaks H and I); with ``PYTHONMALLOC=malloc``, where every object
goes to glibc and its trim, 0.15 (soak J), at the same CPU per message (24.5–25.5 against
24.2–27.0 µs, alternating). The variable is read at interpreter start, so :func:`reexec_with_malloc`
starts the process again with it.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Callable

__all__ = ["limit_arenas", "reexec_with_malloc", "trimmer"]

_M_ARENA_MAX = -8


def _libc():
    try:
        libc = ctypes.CDLL(None)
        return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None
    except OSError:
        return None


def limit_arenas(n: int) -> bool:
    """At most ``n`` malloc arenas from now on (call before threads start); False if not glibc."""
    libc = _libc()
    return bool(libc is not None and libc.mallopt(_M_ARENA_MAX, n))


def trimmer() -> Callable[[], object] | None:
    """A call that hands free heap pages back to the kernel, or None where there is none."""
    libc = _libc()
    return None if libc is None else lambda: libc.malloc_trim(0)


def reexec_with_malloc(module: str, command: str) -> None:
    """Replace this process (same pid) by ``python -m module`` with the same arguments and ``PYTHONMALLOC=malloc``.

    Only when the process was started as ``command`` (``sys.argv[1]``): a program that calls the
    command in-process with arguments of its own is left alone. Nothing either when ``PYTHONMALLOC``
    is already set (the user's choice, or the second start) or off POSIX.
    """
    if "PYTHONMALLOC" in os.environ or os.name != "posix" or sys.argv[1:2] != [command]:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, "-m", module, *sys.argv[1:]], {**os.environ, "PYTHONMALLOC": "malloc"})
