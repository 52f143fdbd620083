"""The registry of steps against what the plan, the schema and the verdict expect of it."""

from __future__ import annotations

import json
import typing
from pathlib import Path

import pytest

from bench.config.plan import Limits, StepName, load_plan
from bench.defaults import FIXTURES
from bench.run import steps as registry
from bench.run.state import UnitState
from bench.run.verdict import unit_checks, unit_statistics

PLANS = FIXTURES / "plans"
SCHEMA = Path(registry.__file__).resolve().parents[2] / "schemas" / "report-1.json"


def test_the_schemas_step_enum_is_the_registrys_measuring_steps() -> None:
    schema = json.loads(SCHEMA.read_text())
    enum = schema["$defs"]["measurement"]["properties"]["step"]["enum"]
    assert enum == list(registry.measuring_steps())


def test_a_plan_may_name_the_registrys_plan_steps_and_no_other() -> None:
    assert typing.get_args(StepName) == registry.PLAN_STEPS
    # The calibration's steps are the calibrate command's, never a plan's.
    assert {"calibration_data", "calibration_write"} <= set(registry.STEPS)
    assert not {"calibration_data", "calibration_write"} & set(registry.PLAN_STEPS)


def test_every_declared_limit_is_a_field_of_the_plans_limits() -> None:
    keys = [spec.limit_key for _, spec in registry.declared_checks() if spec.limit_key]
    assert keys and set(keys) <= set(Limits.model_fields)


def test_the_progress_total_counts_what_each_step_measures() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    per_unit = len(plan.orientation_list()) * plan.repeats  # orientations
    per_unit += sum(step in plan.steps for step in ("motion", "tilt_alarm"))  # one each
    assert registry.expected_measurements(plan, plan.steps, 3) == 3 * per_unit


@pytest.mark.parametrize("left_out", ["power_on", "orientations", "motion", "tilt_alarm"])
def test_a_check_whose_step_is_not_in_the_plan_is_skipped(left_out: str) -> None:
    """Every declared check is in the unit's list; those of a step left out say so."""
    plan = load_plan(PLANS / "acceptance.toml")
    steps = [step for step in plan.steps if step != left_out]
    unit = UnitState(0, "pty")
    statistics = unit_statistics(unit, plan.limits.rms_confidence)
    checks = unit_checks(unit, statistics, plan, 31.2, steps, {})
    declared = [spec.name for _, spec in registry.declared_checks()]
    assert [check.name for check in checks] == declared
    left = {spec.name for spec in registry.step(left_out).checks}
    assert left
    for check in checks:
        if check.name in left:
            assert (check.outcome, check.detail) == ("skipped", "not in the plan")
        else:
            assert check.detail != "not in the plan"


def test_a_unit_that_failed_its_self_test_is_judged_on_it_alone() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    unit = UnitState(0, "pty", measuring=False, latitude_range="PARAM_RANGE")
    unit.self_test = {"power_on": {"passed": False, "faults": ["GYRO_X"]}}
    statistics = unit_statistics(unit, plan.limits.rms_confidence)
    checks = {c.name: c for c in unit_checks(unit, statistics, plan, 31.2, plan.steps, {})}
    assert checks["self_test"].outcome == "fail"
    assert checks["latitude_range"].outcome == "pass"
    refused = [c for name, c in checks.items() if name not in ("self_test", "latitude_range")]
    assert refused and all(c.outcome == "skipped" for c in refused)
    assert all("SELF_TEST_FAILED" in c.detail for c in refused)
