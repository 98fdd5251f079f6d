"""What a real sensor said about a sweep: a plain record, light to import (the receiver process makes it,
the loop reads it; :mod:`mooring.cell.frames` carries it with each frame)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorNote:
    """What a real sensor said about a sweep (``mooring.cell.ouster``): its ``frame_id``, whether every
    column came (``complete``; else ``problem`` says why, and the sweep is never used), its valid columns,
    its first and last column time stamps on the sensor's clock [ns], and the sensor-to-host clock offset
    [ns] with its spread [ns] as estimated when the sweep ended."""

    frame_id: int
    complete: bool
    problem: str | None
    valid_columns: int
    t_first_ns: int
    t_last_ns: int
    clock_offset_ns: int
    clock_spread_ns: float
    host_ready_ns: int = 0  # live: the arrival of the packet that made the sweep ready [ns, time.monotonic_ns]
    host_decoded_ns: int = 0  # live: when its scan was built and queued for the loop [ns, time.monotonic_ns]
    window_columns: int = 0  # live: the destaggered columns perception is given (the window's width; 0: none)
