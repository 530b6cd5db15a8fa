"""glibc's allocator as the recorder sets it up: what ``heap_stats`` sees, and large blocks kept out of the heap."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from wavetele.recording.allocator import heap_stats

pytestmark = pytest.mark.skipif(heap_stats() is None, reason="not glibc")


def test_heap_stats_counts_a_large_block_as_mapped() -> None:
    before = heap_stats()
    block = bytearray(64 << 20)
    after = heap_stats()
    assert after["mmapped"] - before["mmapped"] >= 64 << 20
    assert all(isinstance(v, int) and v >= 0 for v in after.values())
    del block


_SECOND_BLOCK = """
import sys
from wavetele.recording.allocator import heap_stats, map_large
if sys.argv[1] == "map":
    map_large(128 << 10)
first = bytearray(2 << 20)
del first
before = heap_stats()["mmapped"]
second = bytearray(2 << 20)
print(heap_stats()["mmapped"] - before)
"""


@pytest.mark.parametrize("mode", ["map", "default"])
def test_after_map_large_a_freed_block_does_not_move_the_next_one_into_the_heap(mode: str) -> None:
    """Without it glibc raises its threshold to a freed mapped block's size, and the next such block is heap.

    In a fresh interpreter: in a long-lived one, free heap space left by earlier work can serve the
    block whatever the threshold (glibc maps only when the heap must grow)."""

    # any MALLOC_* variable (Dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its parent, for one) turns off the dynamic
    # threshold this test is about
    glibc_defaults = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"}

    def second_block_mapped() -> int:
        run = subprocess.run(
            [sys.executable, "-c", _SECOND_BLOCK, mode],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
            env=glibc_defaults,
        )
        return int(run.stdout)

    if mode == "map":
        assert second_block_mapped() >= 2 << 20
    else:
        assert second_block_mapped() == 0
