"""From a unit's measurements to its checks, statistics and verdict, against the plan's limits.

What a unit did not deliver in a run that went to its end (no valid answer, no first north)
is the unit's failure; only a run that ended early leaves checks `error`, because then the
bench, not the unit, could not finish them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bench.run import acceptance
from bench.run import checks as c
from bench.run import steps as registry
from bench.run.evaluate import ANGLE_KEYS
from bench.run.state import UnitState
from bench.run.steps.base import Judging


def accuracy_errors(measurements: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    """The errors of the measurements the decision judges (`acceptance.judged`): azimuth,
    pitch and roll from the same valid results."""
    return [m.error[key] for m in acceptance.judged(measurements)]


def unit_statistics(unit: UnitState, confidence: float) -> dict[str, dict[str, float]]:
    return {
        key: c.error_statistics(accuracy_errors(unit.measurements, key), confidence).as_dict()
        for key in ANGLE_KEYS
    }


def unit_checks(
    unit: UnitState,
    statistics: Mapping[str, Mapping[str, Any]],
    plan: Any,
    latitude_deg: float,
    steps: Sequence[str],
    skipped: Mapping[str, str],
    ended_early: str | None = None,
    *,
    not_judged: Mapping[str, str] | None = None,
) -> list[c.Check]:
    """Every check of the plan for one unit, in the report's order, from its `statistics`
    (`unit_statistics`). `skipped` maps a step the station could not run to the reason;
    `ended_early` is why the run stopped, if it did; `not_judged` maps a step that ran but
    is not this run's verdict to the reason (its checks are shown skipped)."""
    step_set = set(steps)
    unjudged = not_judged or {}

    def missing(name: str, reason: str) -> c.Check:
        if ended_early is not None:
            return c.failed_to_run(name, f"{reason}: run ended early: {ended_early}")
        return c.not_delivered(name, reason)

    judging = Judging(unit, statistics, plan, latitude_deg, skipped, missing)
    # A unit whose self-test failed refuses MEASURE: its verdict is the self-test's.
    refused = "not measured: the self-test failed (MEASURE answers SELF_TEST_FAILED)"
    checks: list[c.Check] = []
    for name in registry.REPORT_ORDER:
        step = registry.step(name)
        judged = [spec for spec in step.checks if unit.measuring or not spec.needs_measuring]
        checks += [c.skipped(spec.name, refused) for spec in step.checks if spec not in judged]
        if not judged:
            continue
        if name not in step_set and not step.judged_always:
            checks += [c.skipped(spec.name, "not in the plan") for spec in judged]
        elif name in unjudged:
            checks += [c.skipped(spec.name, unjudged[name]) for spec in judged]
        elif step.judge is not None:
            checks += step.judge(judging)
    return checks
