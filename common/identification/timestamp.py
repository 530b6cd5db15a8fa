"""Delay from packet timestamps (sender send time vs receiver arrival time, clock offset applied).

Needs synchronised clocks (see the NTP-style exchange of the processes); it is the oracle
the correlators are judged against when netem's truth is not at hand.
"""

from __future__ import annotations

from wavetele.common.identification.base import DelayEstimate

__all__ = ["TimestampEstimator"]


class TimestampEstimator:
    """Reports the transit time of the newest packet (the one the loop holds)."""

    def __init__(self) -> None:
        self._newest_k = -1
        self._estimate = DelayEstimate(0.0, 0.0, False)

    def on_packet(self, k: int, value: float, delay_s: float) -> None:
        if k > self._newest_k:
            self._newest_k = k
            self._estimate = DelayEstimate(delay_s, 1.0, True)

    def on_tick(self, j: int, held: float) -> None:
        pass

    def estimate(self) -> DelayEstimate:
        return self._estimate
