"""Where the table is told to stand for a measurement: the bench's one Orientation.

A plan's list makes them (`bench.config.plan.Plan.orientation_list`: `index` is the place
in that list); the motion and tilt-alarm steps, which stand outside it, use their own
negative indices (MOTION_INDEX, TILT_ALARM_INDEX).
"""

from __future__ import annotations

from dataclasses import dataclass

MOTION_INDEX = -1
TILT_ALARM_INDEX = -2


@dataclass(frozen=True)
class Orientation:
    azimuth_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    index: int = 0

    @property
    def tilted(self) -> bool:
        return self.pitch_deg != 0.0 or self.roll_deg != 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "azimuth_deg": self.azimuth_deg,
            "pitch_deg": self.pitch_deg,
            "roll_deg": self.roll_deg,
        }
