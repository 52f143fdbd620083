"""From a unit's measurements to its checks, statistics and verdict, against the plan's limits.

What a unit did not deliver in a run that went to its end (no valid answer, no first north)
is the unit's failure; only a run that ended early leaves checks `error`, because then the
bench, not the unit, could not finish them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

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
    """The errors of the orientation measurements that gave a valid answer."""
    return [
        m["error"][key]
        for m in measurements
        if m["step"] == "orientation" and m["error"][key] is not None
    ]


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


def _accuracy(
    unit: UnitState, statistics: Mapping[str, Mapping[str, Any]], limits: Any, missing: Missing
) -> list[c.Check]:
    azimuth, pitch, roll = (statistics[k] for k in ANGLE_KEYS)
    if azimuth["n"] == 0:
        return [missing(name, "no valid orientation measurement") for name in ACCURACY_CHECKS]
    firmware = [
        m["error"]["firmware_arithmetic_deg"]
        for m in unit.measurements
        if m["error"]["firmware_arithmetic_deg"] is not None
    ]
    return [
        c.check_limit(
            "azimuth_rms_deg",
            azimuth["rms"],
            limits.azimuth_rms_deg,
            "deg",
            upper_bound=azimuth["rms_upper_bound"],
            detail=f"n={azimuth['n']}, {limits.rms_confidence:.0%} upper bound "
            f"{azimuth['rms_upper_bound']:.4f} deg",
        ),
        c.check_limit("azimuth_max_abs_deg", azimuth["max_abs"], limits.azimuth_max_abs_deg, "deg"),
        c.check_limit(
            "azimuth_mean_deg", azimuth["mean"], limits.azimuth_mean_deg, "deg", absolute=True
        ),
        c.check_limit("pitch_max_abs_deg", pitch["max_abs"], limits.pitch_max_abs_deg, "deg"),
        c.check_limit("roll_max_abs_deg", roll["max_abs"], limits.roll_max_abs_deg, "deg"),
        c.check_limit(
            "firmware_arithmetic_deg",
            max(firmware) if firmware else None,
            limits.firmware_arithmetic_deg,
            "deg",
            detail="unit's answer against ICD part C recomputed from its RAW",
        ),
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
    limits: Any,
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
            checks.append(_time_to_first_north(unit, limits, missing))
        if "orientations" in step_set:
            checks += _accuracy(unit, statistics, limits, missing)
        checks += [_flag_check(name, unit, step_set, skipped, missing) for name in FLAG_CHECKS]
    checks.append(_latitude_range(unit, step_set, missing))
    return checks
