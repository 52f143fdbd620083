"""From a unit's measurements to its checks, statistics and verdict, against the plan's limits.

What a unit did not deliver in a run that went to its end (no valid answer, no first north)
is the unit's failure; only a run that ended early leaves checks `error`, because then the
bench, not the unit, could not finish them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from bench.decision.rules import RuleResult
from bench.run import acceptance
from bench.run import checks as c
from bench.run.evaluate import ANGLE_KEYS
from bench.run.state import UnitState

# Every check that needs the unit to measure, with the plan step that provides its data.
MEASURING_CHECKS = (
    ("power_on", "time_to_first_north_s"),
    ("orientations", "azimuth_rms_deg"),
    ("orientations", "azimuth_max_abs_deg"),
    ("orientations", "azimuth_mean_deg"),
    ("orientations", "pitch_max_abs_deg"),
    ("orientations", "roll_max_abs_deg"),
    ("orientations", "firmware_arithmetic_deg"),
    ("orientations", "valid_results"),
    ("orientations", "latitude_used_deg"),
    ("motion", "motion_detected"),
    ("tilt_alarm", "tilt_alarm"),
)
ACCURACY_CHECKS = tuple(name for step, name in MEASURING_CHECKS if step == "orientations")
FLAG_CHECKS = {
    "motion_detected": ("motion", "MOTION"),
    "tilt_alarm": ("tilt_alarm", "TILT_EXCEEDED"),
}

Missing = Callable[[str, str], c.Check]


def accuracy_errors(measurements: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    """The errors of the measurements the decision judges (`acceptance.judged`): azimuth,
    pitch and roll from the same valid results."""
    return [m["error"][key] for m in acceptance.judged(measurements)]


def unit_statistics(unit: UnitState, confidence: float) -> dict[str, dict[str, float]]:
    return {
        key: c.error_statistics(accuracy_errors(unit.measurements, key), confidence).as_dict()
        for key in ANGLE_KEYS
    }


def _self_test_check(self_test: Mapping[str, Any], missing: Missing) -> c.Check:
    reports = {name: report for name, report in self_test.items() if report is not None}
    if not reports:
        return missing("self_test", "no self-test report received")
    failed = {name: r for name, r in reports.items() if not r["passed"]}
    if not failed:
        return c.check_expected("self_test", True, True, "power-on and commanded reports")
    faults = sorted({fault for report in failed.values() for fault in report["faults"]})
    detail = f"{', '.join(sorted(failed))} self-test failed: {', '.join(faults) or 'no fault bit'}"
    return c.check_expected("self_test", False, True, detail)


def _time_to_first_north(unit: UnitState, limits: Any, missing: Missing) -> c.Check:
    name = "time_to_first_north_s"
    if unit.time_to_first_north_s is not None:
        return c.check_limit(name, unit.time_to_first_north_s, limits.time_to_first_north_s, "s")
    if "AUTO_MEASURE" not in unit.capabilities:
        return c.skipped(name, "the unit does not measure at power-on (capability b0 clear)")
    flags = (unit.first_north or {}).get("flags")
    reason = f"automatic result not valid: {', '.join(flags)}" if flags else "no automatic result"
    return missing(name, reason)


# Why a sequential look failed a check whose estimate alone is within its limit.
_SEQUENTIAL_FAILS = {
    "rms_bad": ("azimuth_rms_deg", "sum of squares at or beyond the SPRT's fail boundary"),
    "mean_bad": ("azimuth_mean_deg", "|mean| proven beyond its limit"),
}


def _rule_detail(result: RuleResult, bound: float | None, confidence: float) -> str:
    if result.rule == "guarded":
        shown = f", {confidence:.0%} upper bound {bound:.4f} deg" if bound is not None else ""
        return f"n={result.n}, guarded{shown}"
    risk = result.consumer_risk or 0.0
    at = result.consumer_risk_at_rms_deg or 0.0
    return f"n={result.n}, simple: consumer's risk {risk:.1%} at true RMS {at:g} deg"


def azimuth_checks(plan: Any, unit: UnitState) -> list[c.Check]:
    """The three azimuth accuracy checks from the plan's rule (bench.decision.rules) on the
    judged errors; under a sequential plan at the confidence of its looks, and a look that
    failed the unit on its sum of squares or its mean fails that check."""
    limits = acceptance.accuracy_limits(plan)
    errors = acceptance.errors_of(unit.measurements)
    stopped = (unit.decision or {}).get("stopped") or {}
    if plan.decision.sequential:
        # The design's confidence does not depend on the list's length: the plan's will do
        # for a unit not yet looked at (a run that ended early).
        limits = acceptance.design_for(plan, len(plan.orientation_list())).rule_limits(limits)
    result = acceptance.rule_result(plan, errors, limits)
    failed = _SEQUENTIAL_FAILS.get(stopped.get("reason", ""))
    checks = []
    for decision in result.checks:
        outcome, detail = (
            decision.outcome,
            _rule_detail(result, decision.bound, limits.confidence),
        )
        if failed is not None and failed[0] == decision.name:
            outcome = "fail"
            detail = f"{detail}; sequential test after {stopped['after']}: {failed[1]}"
        mean = decision.name == "azimuth_mean_deg"
        checks.append(
            c.Check(
                decision.name,
                decision.estimate,
                decision.limit,
                "abs<=" if mean else "<=",
                "deg",
                outcome,  # type: ignore[arg-type]
                detail,
            )
        )
    return sorted(checks, key=lambda check: ACCURACY_CHECKS.index(check.name))


def _valid_results(unit: UnitState, limits: Any) -> c.Check:
    invalid = acceptance.invalid_results(unit.measurements)
    named = "; ".join(
        f"orientation {m['orientation_index']}: {', '.join(m['measured']['flags']) or 'no flag'}"
        for m in invalid
    )
    return c.check_limit(
        "valid_results",
        len(invalid),
        limits.invalid_results,
        "results",
        detail=f"without VALID at a still orientation: {named}" if invalid else "",
    )


def _latitude_used(unit: UnitState, latitude_deg: float, limits: Any) -> c.Check:
    used = [m["measured"]["latitude_deg"] for m in acceptance.judged(unit.measurements)]
    gap = max(abs(value - latitude_deg) for value in used)
    return c.check_limit(
        "latitude_used_deg",
        gap,
        limits.latitude_used_deg,
        "deg",
        detail=f"RESULT latitude against the station's {latitude_deg:g} deg",
    )


def _accuracy(
    unit: UnitState,
    statistics: Mapping[str, Mapping[str, Any]],
    plan: Any,
    latitude_deg: float,
    missing: Missing,
) -> list[c.Check]:
    limits = plan.limits
    azimuth, pitch, roll = (statistics[k] for k in ANGLE_KEYS)
    if azimuth["n"] == 0:
        checks = [missing(name, "no valid orientation measurement") for name in ACCURACY_CHECKS]
        return [_valid_results(unit, limits) if ch.name == "valid_results" else ch for ch in checks]
    firmware = [
        m["error"]["firmware_arithmetic_deg"]
        for m in unit.measurements
        if m["error"]["firmware_arithmetic_deg"] is not None
    ]
    return [
        *azimuth_checks(plan, unit),
        c.check_limit("pitch_max_abs_deg", pitch["max_abs"], limits.pitch_max_abs_deg, "deg"),
        c.check_limit("roll_max_abs_deg", roll["max_abs"], limits.roll_max_abs_deg, "deg"),
        c.check_limit(
            "firmware_arithmetic_deg",
            max(firmware) if firmware else None,
            limits.firmware_arithmetic_deg,
            "deg",
            detail="unit's answer against ICD part C recomputed from its RAW",
        ),
        _valid_results(unit, limits),
        _latitude_used(unit, latitude_deg, limits),
    ]


def _flag_check(
    name: str, unit: UnitState, steps: set[str], skipped: Mapping[str, str], missing: Missing
) -> c.Check:
    step, flag = FLAG_CHECKS[name]
    if step not in steps:
        return c.skipped(name, "not in the plan")
    if step in skipped:
        return c.skipped(name, skipped[step])
    found = [m for m in unit.measurements if m["step"] == step]
    if not found:
        return missing(name, "no result")
    measured = found[-1]["measured"]
    flags = measured["flags"]
    shown = flag in flags and "VALID" not in flags and measured["azimuth_deg"] is None
    return c.check_expected(name, shown, True, f"flags: {', '.join(flags) or 'none'}")


def _latitude_range(unit: UnitState, steps: set[str], missing: Missing) -> c.Check:
    if "latitude_range" not in steps:
        return c.skipped("latitude_range", "not in the plan")
    if unit.latitude_range is None:
        return missing("latitude_range", "not measured")
    return c.check_expected(
        "latitude_range",
        unit.latitude_range,
        "PARAM_RANGE",
        "SET_LATITUDE out of range must be refused",
    )


def unit_checks(
    unit: UnitState,
    statistics: Mapping[str, Mapping[str, Any]],
    plan: Any,
    latitude_deg: float,
    steps: Sequence[str],
    skipped: Mapping[str, str],
    ended_early: str | None = None,
) -> list[c.Check]:
    """Every check of the plan for one unit, in the report's order, from its `statistics`
    (`unit_statistics`). `skipped` maps a step the station could not run to the reason;
    `ended_early` is why the run stopped, if it did."""
    step_set = set(steps)

    def missing(name: str, reason: str) -> c.Check:
        if ended_early is not None:
            return c.failed_to_run(name, f"{reason}: run ended early: {ended_early}")
        return c.not_delivered(name, reason)

    checks = [_self_test_check(unit.self_test, missing)]
    if not unit.measuring:
        # A unit whose self-test failed refuses MEASURE: its verdict is the self-test's.
        reason = "not measured: the self-test failed (MEASURE answers SELF_TEST_FAILED)"
        checks += [c.skipped(name, reason) for _, name in MEASURING_CHECKS]
    else:
        if "power_on" in step_set:
            checks.append(_time_to_first_north(unit, plan.limits, missing))
        if "orientations" in step_set:
            checks += _accuracy(unit, statistics, plan, latitude_deg, missing)
        checks += [_flag_check(name, unit, step_set, skipped, missing) for name in FLAG_CHECKS]
    checks.append(_latitude_range(unit, step_set, missing))
    return checks
