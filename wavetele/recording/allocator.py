"""glibc allocator settings for a process whose memory must stay flat for hours (the recorder).

Its samples are allocated on Zenoh's threads and freed on the writer's, and each chunk needs
megabyte buffers. glibc gives every thread its own arena (up to 8 per core) and keeps freed
pages: over 10-minute soaks the resident size climbed in steps while the Python heap stayed
flat (tracemalloc: 40.9 → 41.2 MiB from minute 2 to 8). Fewer arenas share freed memory between
threads, and a trim after each flush returns what is free. Elsewhere than glibc both are no-ops.
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable

__all__ = ["heap_stats", "limit_arenas", "map_large", "trimmer"]

_M_ARENA_MAX = -8
_M_MMAP_THRESHOLD = -3
# struct mallinfo2 (glibc ≥ 2.33): every field a size_t, summed over all arenas
_MALLINFO2 = ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in _MALLINFO2]


@functools.cache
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


def map_large(nbytes: int) -> bool:
    """Blocks of at least ``nbytes`` get mappings of their own, returned to the kernel when freed; False if not glibc.

    Setting it also stops glibc from raising the threshold to the largest mapped block freed so far
    (the recorder's ≈ 1.2 MiB chunk buffers): past that, every chunk grew inside the heap by
    realloc and left holes. Two soaks with that (N, O): the heap's free bytes +1.0 and +4.0 MiB after the warm-up.
    """
    libc = _libc()
    return bool(libc is not None and libc.mallopt(_M_MMAP_THRESHOLD, nbytes))


def trimmer() -> Callable[[], object] | None:
    """A call that hands free heap pages back to the kernel, or None where there is none."""
    libc = _libc()
    return None if libc is None else lambda: libc.malloc_trim(0)


def heap_stats() -> dict[str, int] | None:
    """Bytes of the C heap in use, free but kept, and in separate mappings (``mallinfo2``), or None where there is none.

    Tells a leak (in use grows) from fragmentation (free grows) when the resident size climbs.
    """
    libc = _libc()
    fn = getattr(libc, "mallinfo2", None) if libc is not None else None
    if fn is None:
        return None
    fn.restype = _Mallinfo2
    m = fn()
    return {"in_use": m.uordblks, "free": m.fordblks, "mmapped": m.hblkhd, "arena": m.arena}
