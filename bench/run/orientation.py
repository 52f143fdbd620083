"""Where the table is told to stand for a measurement: the run's one Orientation.

`index` is the position in the plan's orientation list; the motion and tilt-alarm steps,
which stand outside that list, use their own negative indices (MOTION_INDEX, TILT_ALARM_INDEX).
"""

from __future__ import annotations

from dataclasses import dataclass

from bench.run import evaluate

MOTION_INDEX = -1
TILT_ALARM_INDEX = -2


@dataclass(frozen=True)
class Orientation:
    index: int
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float

    @property
    def tilted(self) -> bool:
        return self.pitch_deg != 0.0 or self.roll_deg != 0.0

    def as_dict(self) -> dict[str, float]:
        return evaluate.angles(self.azimuth_deg, self.pitch_deg, self.roll_deg)


def plan_orientations(plan: object) -> list[Orientation]:
    """The plan's orientation list (explicit, then the grid's) as the run's Orientations."""
    return [
        Orientation(i, o.azimuth_deg, o.pitch_deg, o.roll_deg)
        for i, o in enumerate(plan.orientation_list())  # type: ignore[attr-defined]
    ]
