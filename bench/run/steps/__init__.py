"""The registry of steps: every step a procedure can run, in the order a plan lists them.

The plan's valid step names, preflight's targets, the progress total, resume and the
verdict's checks all come from here; the sequencer runs a plan's steps by name from it.
A new step is one module with a `STEP` (bench.run.steps.base.Step) and one line below.
"""

from __future__ import annotations

from collections.abc import Iterable

from bench.run.steps import (
    calibration_data,
    calibration_write,
    latitude_range,
    motion,
    orientations,
    power_on,
    self_test,
    tilt_alarm,
)
from bench.run.steps.base import CheckSpec, Step

STEPS: dict[str, Step] = {
    step.name: step
    for step in (
        power_on.STEP,
        self_test.STEP,
        latitude_range.STEP,
        orientations.STEP,
        motion.STEP,
        tilt_alarm.STEP,
        calibration_data.STEP,
        calibration_write.STEP,
    )
}
# The names a plan's `steps` may list, in the registry's order.
PLAN_STEPS = tuple(name for name, step in STEPS.items() if step.in_plan)
# Steps that read a plan section of their own name.
STEPS_WITH_SECTION = tuple(name for name, step in STEPS.items() if step.section is not None)
# The order a unit's checks appear in its report: the self-test first, the latitude range
# (which a unit that fails its self-test still answers) last.
REPORT_ORDER = ("self_test", "power_on", "orientations", "motion", "tilt_alarm", "latitude_range")


def step(name: str) -> Step:
    return STEPS[name]


def measuring_steps() -> tuple[str, ...]:
    """Every `step` value a measurement record may hold (the report schema's enum)."""
    return tuple(kind for s in STEPS.values() for kind in s.measures)


def expected_measurements(plan: object, steps: Iterable[str], units: int) -> int:
    """How many measurements `steps` make under `plan` on `units` units (the progress total)."""
    return sum(STEPS[name].expected(plan) for name in steps) * units


def declared_checks() -> list[tuple[Step, CheckSpec]]:
    """Every declared check with its step, in the report's order."""
    return [(STEPS[name], spec) for name in REPORT_ORDER for spec in STEPS[name].checks]


def table_targets(plan: object, steps: Iterable[str]) -> list[tuple[str, object]]:
    """Every attitude `steps` send the table to, named as an error would name it."""
    return [target for name in steps for target in STEPS[name].targets(plan)]
