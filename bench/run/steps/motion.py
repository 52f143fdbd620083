"""Motion: the table turns during a measurement; the result must be flagged MOTION."""

from __future__ import annotations

from typing import TYPE_CHECKING

from bench.instruments import TableError
from bench.orientation import MOTION_INDEX, Orientation
from bench.run import checks as c
from bench.run.steps.base import CheckSpec, Judging, Step
from bench.run.steps.flags import flag_check

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer


def run(seq: Sequencer) -> None:
    motion = seq.plan.motion
    pending = seq.not_yet_measured("motion")
    if not pending:
        return
    here = seq.table_attitude()
    orientation = Orientation(
        here["azimuth_deg"], here["pitch_deg"], here["roll_deg"], index=MOTION_INDEX
    )
    seq.timeline(f"table turning at {motion.rate_dps} deg/s")
    seq.table.start_rate(motion.rate_dps)
    try:
        seq.each_unit(
            lambda s: seq.measure(s, "motion", orientation, 0, motion.sample_s, here), pending
        )
    finally:
        if not seq.table.stop():
            raise TableError(f"{seq.table.url}: STOP after the motion check not taken")


CHECKS = (CheckSpec("motion_detected", "", "==", None, "MOTION flagged, no VALID, no azimuth"),)


def judge(j: Judging) -> list[c.Check]:
    return [flag_check("motion_detected", "motion", "MOTION", j)]


STEP = Step(
    "motion",
    run,
    measures=("motion",),
    expected=lambda plan: 1,
    checks=CHECKS,
    judge=judge,
    section="motion",
)
