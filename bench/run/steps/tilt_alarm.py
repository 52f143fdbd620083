"""Tilt alarm: the table tilted past 15 degrees; the result must be flagged TILT_EXCEEDED."""

from __future__ import annotations

from typing import TYPE_CHECKING

from bench.orientation import TILT_ALARM_INDEX, Orientation
from bench.run import checks as c
from bench.run.steps.base import CheckSpec, Judging, Step
from bench.run.steps.flags import flag_check

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer

# The tilt alarm needs a flag, not an azimuth: the shortest sample MEASURE takes is enough.
TILT_ALARM_SAMPLE_S = 1.0


def run(seq: Sequencer) -> None:
    alarm = seq.plan.tilt_alarm
    if not seq.table_can_tilt():
        seq.skip("tilt_alarm", "the table has no tilt axes")
        return
    pending = seq.not_yet_measured("tilt_alarm")
    if pending:
        orientation = Orientation(
            alarm.azimuth_deg, alarm.pitch_deg, alarm.roll_deg, index=TILT_ALARM_INDEX
        )
        seq.measure_all(pending, "tilt_alarm", orientation, 0, TILT_ALARM_SAMPLE_S)


CHECKS = (CheckSpec("tilt_alarm", "", "==", None, "TILT_EXCEEDED flagged, no VALID, no azimuth"),)


def judge(j: Judging) -> list[c.Check]:
    return [flag_check("tilt_alarm", "tilt_alarm", "TILT_EXCEEDED", j)]


STEP = Step(
    "tilt_alarm",
    run,
    measures=("tilt_alarm",),
    expected=lambda plan: 1,
    checks=CHECKS,
    judge=judge,
    targets=lambda plan: [("tilt_alarm", plan.tilt_alarm)],
    section="tilt_alarm",
)
