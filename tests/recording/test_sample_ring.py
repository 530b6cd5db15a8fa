"""The recorder's ring: FIFO order, refusal when full, wrap-around, several producers, memory taken at start."""

from __future__ import annotations

import threading
from collections import deque
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavetele.recording.sample_ring import SampleRing

_OPS = st.lists(st.one_of(st.tuples(st.just("put"), st.integers(0, 5), st.binary(max_size=300)), st.just(("get",))), max_size=400)


@settings(max_examples=200, deadline=None)
@given(capacity=st.integers(64, 2048), ops=_OPS)
def test_it_behaves_as_a_bounded_fifo(capacity: int, ops: list) -> None:
    """Against a deque: same records out in the same order; a put is refused exactly when the bytes do not fit."""
    ring, model = SampleRing(capacity), deque()
    for i, op in enumerate(ops):
        if op[0] == "put":
            record, need, used = (f"wavetele/s/k{op[1]}", i, op[2]), 16 + len(op[2]), ring.used
            accepted = ring.put(*record)
            if accepted:
                model.append(record)
            # a wrap skips less than one record's size, so: room for two always fits, no room never does
            assert accepted or used + 2 * need > capacity
            assert not accepted or used + need <= capacity
        else:
            assert ring.get() == (model.popleft() if model else None)
        assert len(ring) == len(model)
        assert 0 <= ring.used <= capacity


def test_a_full_ring_refuses_and_takes_again_once_drained() -> None:
    ring = SampleRing(1024)
    n = 0
    while ring.put("k", n, bytes(100)):
        n += 1
    assert n == 1024 // 116 and len(ring) == n
    assert ring.get() == ("k", 0, bytes(100))
    assert ring.put("k", n, bytes(100))  # the freed space is at the start: the record wraps
    got = [ring.get() for _ in range(n)]
    assert [t for _, t, _ in got] == list(range(1, n + 1)) and ring.get() is None and ring.used == 0


def test_a_record_larger_than_the_ring_is_refused() -> None:
    ring = SampleRing(256)
    assert not ring.put("k", 0, bytes(241)) and ring.put("k", 1, bytes(240)) and ring.get() == ("k", 1, bytes(240))


def test_producers_on_several_threads_lose_nothing_and_keep_each_ones_order() -> None:
    ring, per_thread, got = SampleRing(8192), 20_000, []
    done = threading.Event()

    def produce(tid: int) -> None:
        for i in range(per_thread):
            while not ring.put(f"t{tid}", i, i.to_bytes(4, "little") * (i % 7)):
                pass  # full: the consumer will make room

    def consume() -> None:
        while not (done.is_set() and len(ring) == 0):
            item = ring.get()
            if item is not None:
                got.append(item)

    consumer = threading.Thread(target=consume)
    producers = [threading.Thread(target=produce, args=(t,)) for t in range(3)]
    consumer.start()
    for p in producers:
        p.start()
    for p in producers:
        p.join(timeout=60)
    done.set()
    consumer.join(timeout=60)
    assert len(got) == 3 * per_thread
    for t in range(3):
        mine = [(i, data) for topic, i, data in got if topic == f"t{t}"]
        assert [i for i, _ in mine] == list(range(per_thread))
        assert all(data == i.to_bytes(4, "little") * (i % 7) for i, data in mine)


def _rss_anon_kib() -> int:
    line = next(ln for ln in Path("/proc/self/status").read_text().splitlines() if ln.startswith("RssAnon:"))
    return int(line.split()[1])


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_its_memory_is_resident_from_the_start() -> None:
    """A backlog must not grow the process: every page of the buffer is touched when the ring is made."""
    before = _rss_anon_kib()
    ring = SampleRing(32 << 20)
    after = _rss_anon_kib()
    assert after - before >= 31 * 1024
    for i in range(50_000):
        assert ring.put("wavetele/s/m2s/recv", i, bytes(150))
    assert _rss_anon_kib() - after < 2 * 1024
