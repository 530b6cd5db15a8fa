"""A station's telemetry row: the loop's own columns first, then the station's fields (``x.0``, ``x.1``… for n DOF).

The station process appends one row per tick to its batch (``wavetele.common.batch``); the names
travel in every batch, so a reader needs nothing else to turn a row back into a map.
"""

from __future__ import annotations

__all__ = ["LOOP_FIELDS", "telemetry_names"]

# tick number, the loop's wake time (sender's wall clock), how late it woke and how long the previous tick's body took,
# packets taken this tick, whether the peer counts as present, packets rejected so far, the clock offset in force
LOOP_FIELDS = ("tick", "t_ns", "late_us", "body_us", "rx_n", "peer_alive", "rejected", "clock_offset_ns")


def telemetry_names(station_fields: tuple[str, ...]) -> tuple[str, ...]:
    """The column names of a row: the loop's, then the station's (already expanded for n DOF)."""
    return (*LOOP_FIELDS, *station_fields)
