"""The paced outbox netem sends its truth records through: in order, at the rate, none dropped."""

from __future__ import annotations

import pytest
from wavetele.netem.outbox import PacedOutbox


class Clock:
    def __init__(self) -> None:
        self.t = 0

    def __call__(self) -> int:
        return self.t


def _outbox(rate: float = 1000.0, burst: int = 5) -> tuple[PacedOutbox, list[bytes], Clock]:
    sent: list[bytes] = []
    clock = Clock()
    return PacedOutbox(sent.append, clock, rate_per_s=rate, burst=burst), sent, clock


def test_a_burst_leaves_at_the_rate_in_order_and_complete():
    box, sent, clock = _outbox(rate=1000.0, burst=5)
    for i in range(100):
        box.append(bytes([i]))
    box.send_due()
    assert len(sent) == 5  # the bucket's burst at once
    for _ in range(10):  # 10 ms at 1000/s: ten more
        clock.t += 1_000_000
        box.send_due()
    assert len(sent) == 15
    clock.t += 10**9  # a long pause refills only up to the burst
    box.send_due()
    assert len(sent) == 20 and len(box) == 80 and box.high_water == 100
    box.flush(0.02, sleep=lambda s: setattr(clock, "t", clock.t + round(s * 1e9)))  # 20 ms paced: 20 more
    assert sent == [bytes([i]) for i in range(100)] and len(box) == 0  # and then the rest at once


def test_the_flush_at_the_end_keeps_the_pace_while_its_time_lasts():
    box, sent, clock = _outbox(rate=1000.0, burst=5)
    for i in range(100):
        box.append(bytes([i]))
    times = []
    box.flush(1.0, sleep=lambda s: (times.append(len(sent)), setattr(clock, "t", clock.t + round(s * 1e9))))
    assert sent == [bytes([i]) for i in range(100)]
    assert times[0] == 5 and times[50] <= 56  # the burst, then one a millisecond


def test_a_steady_stream_below_the_rate_is_not_delayed():
    box, sent, clock = _outbox(rate=5000.0, burst=50)
    for i in range(2000):  # 2000/s, one every 0.5 ms, sent as it comes
        box.append(b"x")
        box.send_due()
        assert len(sent) == i + 1
        clock.t += 500_000


@pytest.mark.parametrize(("rate", "burst"), [(0.0, 5), (-1.0, 5), (10.0, 0)])
def test_bad_settings_are_refused(rate, burst):
    with pytest.raises(ValueError, match="rate_per_s"):
        PacedOutbox(lambda b: None, Clock(), rate_per_s=rate, burst=burst)
