"""The recorder's queue: (topic, receive time, payload) records in one buffer that is allocated and touched at start.

A deque of tuples made the recorder's resident size follow its backlog and keep some of it. With
two cores taken by the real-time loops and netem, its writer fell behind by up to 61 000 samples
in soak G (which ended 20.5 MiB larger) and 54 000 in soak L, where Python's block count rose by up
to 164 000 with each backlog: the deque's tuples, strings and payloads. Python's allocator keeps
every pool that a longer-lived object still holds a block of. Here a backlog only fills bytes that
are already resident. Overflow is refused and the caller counts it.

One writer thread calls :meth:`get`; any number of callback threads call :meth:`put`, serialised
by a lock. The writer reads what a put has finished: the GIL orders the copy before the
position that publishes it.
"""

from __future__ import annotations

import mmap
import struct
import threading

__all__ = ["SampleRing"]

_HEAD = struct.Struct("<IIQ")  # payload length, topic id, receive time (ns)
_WRAP = 0xFFFF_FFFF  # a length that means "the rest of the buffer is unused; go on at its start"


class SampleRing:
    """A bounded FIFO of records in ``capacity`` bytes; each record costs its payload plus 16 bytes."""

    def __init__(self, capacity: int) -> None:
        if capacity < 4 * _HEAD.size:
            raise ValueError(f"capacity {capacity} is below {4 * _HEAD.size} bytes")
        self.capacity = capacity
        self._buf = bytearray(capacity)
        self._buf[:: mmap.PAGESIZE] = bytes(len(range(0, capacity, mmap.PAGESIZE)))  # resident now, not mid-run
        self._view = memoryview(self._buf)  # one copy per get (slicing the bytearray made two)
        self._head = 0  # bytes consumed (the writer's), a running count, like _tail
        self._tail = 0  # bytes produced (the callbacks')
        self._puts = 0  # records put (the callbacks', under the lock)
        self._gets = 0  # records got (the writer's)
        self._lock = threading.Lock()
        self._topics: list[str] = []
        self._ids: dict[str, int] = {}

    def __len__(self) -> int:
        return self._puts - self._gets

    @property
    def used(self) -> int:
        """Bytes in the ring, counting the unused tail end a wrap skipped."""
        return self._tail - self._head

    def put(self, topic: str, recv_ns: int, data: bytes) -> bool:
        """Copy one record in; False (nothing copied) when it does not fit in the free space."""
        need = _HEAD.size + len(data)
        cap = self.capacity
        with self._lock:
            tail = self._tail
            pos = tail % cap
            skip = cap - pos if cap - pos < need else 0
            if tail + skip + need - self._head > cap:
                return False
            tid = self._ids.get(topic)
            if tid is None:
                tid = self._ids[topic] = len(self._topics)
                self._topics.append(topic)
            buf = self._buf
            if skip:
                if skip >= 4:
                    struct.pack_into("<I", buf, pos, _WRAP)
                pos = 0
            _HEAD.pack_into(buf, pos, len(data), tid, recv_ns)
            buf[pos + _HEAD.size : pos + need] = data
            self._puts += 1
            self._tail = tail + skip + need
        return True

    def get(self) -> tuple[str, int, bytes] | None:
        """The oldest record, or None when the ring is empty (the writer thread only)."""
        head = self._head
        if head == self._tail:
            return None
        cap = self.capacity
        pos = head % cap
        buf = self._buf
        if cap - pos < _HEAD.size or struct.unpack_from("<I", buf, pos)[0] == _WRAP:
            head += cap - pos
            pos = 0
        n, tid, recv_ns = _HEAD.unpack_from(buf, pos)
        start = pos + _HEAD.size
        data = self._view[start : start + n].tobytes()
        self._gets += 1
        self._head = head + _HEAD.size + n
        return self._topics[tid], recv_ns, data
