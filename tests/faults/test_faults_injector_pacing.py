"""The attacker waits for the receiver (``faults.injector.inject``): two Zenoh sessions on 127.0.0.1, one test.

A receiver whose confirmations come back slowly must hold the attacker back, every confirmation must come after the
packets queued before it, and everything sent must have arrived by the time ``inject`` returns: a run that ends
right after the attack loses no tail (the CI failure of 2026-12-22, where the last 44 packets of every class were
still queued when the run ended).
"""

from __future__ import annotations

import threading
import time

import msgpack
import pytest
import zenoh
from e2e.procs import free_port
from faults.injector import CONFIRM_EVERY, Capture, inject, peer_config
from wavetele.common.keys import SessionKeys
from wavetele.common.packets import M2S, WavePacket, layout
from zenoh.handlers import FifoChannel

SESSION = "pace"
KEY = SessionKeys(SESSION).recv("m2s")  # what the slave listens to
CONFIRM_KEY = SessionKeys(SESSION).clock("slave")  # what the injector asks, as of the slave
REPLY_DELAY_S = 0.25  # a receiver this slow takes ≤ 400 packets a second from an attacker that waits for it
ATTACK_S = 1.5
RATE_HZ = 1000.0


@pytest.mark.timeout(60)
def test_the_attacker_is_held_back_by_slow_confirmations_and_leaves_nothing_in_flight():
    port = free_port()
    arrived = 0
    arrivals_lock = threading.Lock()
    at_reply: list[int] = []  # packets the receiver had taken when it answered each confirmation

    def count_arrivals() -> int:
        """The packets taken so far. They wait in a FIFO that Zenoh's network thread fills in wire order, the
        confirmations in another: once a query is out of its FIFO, every packet sent before it is in this one. (A
        Python callback would count them on a thread of its own, behind the query: 99 of 100 in CI, 2026-12-23.)"""
        nonlocal arrived
        with arrivals_lock:
            while sub.handler.try_recv() is not None:
                arrived += 1
            return arrived

    endpoint = f"tcp/127.0.0.1:{port}"
    with zenoh.open(peer_config(None, listen=endpoint)) as rx, zenoh.open(peer_config(endpoint)) as attacker:
        sub = rx.declare_subscriber(KEY, FifoChannel(100_000))
        confirmations = rx.declare_queryable(CONFIRM_KEY, FifoChannel(64))

        def answer_slowly() -> None:
            for query in confirmations.handler:
                with query:
                    at_reply.append(count_arrivals())
                    time.sleep(REPLY_DELAY_S)
                    query.reply(query.key_expr, msgpack.packb(0))

        answering = threading.Thread(target=answer_slowly, daemon=True)
        answering.start()
        cap = Capture(attacker, KEY, sid=SESSION, direction=M2S)
        genuine = rx.declare_publisher(KEY)
        encode = layout(SESSION, M2S, 1).encode
        deadline = time.monotonic() + 10
        seq = 0
        while cap.newest() is None:  # the attacker forges from a genuine packet it heard
            assert time.monotonic() < deadline, "the attacker never heard the genuine stream"
            genuine.put(encode(WavePacket(SESSION, M2S, 7, seq, seq, time.time_ns(), 0.1, 0.01, 0.0, 0.0, 0.0, 0)))
            seq += 1
            time.sleep(0.01)
        time.sleep(0.2)  # the last genuine packets reach the receiver before the count starts
        count_arrivals()
        with arrivals_lock:
            arrived = 0
        t0 = time.monotonic()
        res = inject(
            attacker, KEY, cap, seconds=ATTACK_S, rate_hz=RATE_HZ, reasons=("not-msgpack", "session"), confirm_key=CONFIRM_KEY
        )
        took_s = time.monotonic() - t0
        at_return = count_arrivals()
        cap.close()
        genuine.undeclare()
        sub.undeclare()
        confirmations.undeclare()

    sent = res.sent.total()
    assert res.confirmed, res
    # every packet had arrived when inject returned: nothing was left in the attacker's queue
    assert at_return == sent, (at_return, sent)
    # held back: unthrottled it sends RATE_HZ × ATTACK_S; waiting for each reply it cannot outrun the receiver
    assert sent < 0.8 * RATE_HZ * ATTACK_S, (sent, res.confirmations, took_s)
    assert res.longest_wait_s >= 0.5 * REPLY_DELAY_S, res.longest_wait_s
    # each confirmation was answered only after the packets queued before it (the k-th after k × CONFIRM_EVERY)
    assert len(at_reply) == res.confirmations
    late = [(k, n) for k, n in enumerate(at_reply, 1) if n < min(k * CONFIRM_EVERY, sent)]
    assert not late, late
