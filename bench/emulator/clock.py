"""Instrument time for the emulator: the host's monotonic clock sped up by a time scale.

The unit's timings (A.5) and the table's motion are defined in instrument seconds. With a
time scale K the emulator lives K times faster than the wall, so CI can run a three-minute
power-on in two seconds while every duration the unit reports stays in instrument time.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class InstrumentClock:
    """Maps wall time to instrument time: instrument = (wall - wall_at_start) * time_scale."""

    def __init__(self, time_scale: float = 1.0, wall: Callable[[], float] = time.monotonic):
        if not time_scale > 0:
            raise ValueError(f"time_scale must be positive, not {time_scale!r}")
        self.time_scale = float(time_scale)
        self._wall = wall
        self._wall_at_start = wall()

    def now(self) -> float:
        """Instrument seconds since the clock was made."""
        return (self._wall() - self._wall_at_start) * self.time_scale

    def wall_at(self, instrument_t: float) -> float:
        """The wall (monotonic) time at which the clock reads `instrument_t`."""
        return self._wall_at_start + instrument_t / self.time_scale
