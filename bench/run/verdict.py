"""From a unit's measurements to its checks, statistics and verdict, against the plan's limits."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from bench.run import checks as c
from bench.run.state import UnitState

STATISTIC_KEYS = ("azimuth_deg", "pitch_deg", "roll_deg")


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
        for key in STATISTIC_KEYS
    }


def _self_test_check(self_test: Mapping[str, Any]) -> c.Check:
    reports = {name: report for name, report in self_test.items() if report is not None}
    if not reports:
        return c.failed_to_run("self_test", "no self-test report received")
    failed = {name: r for name, r in reports.items() if not r["passed"]}
    if not failed:
        return c.check_expected("self_test", True, True, "power-on and commanded reports")
    faults = sorted({fault for report in failed.values() for fault in report["faults"]})
    detail = f"{', '.join(sorted(failed))} self-test failed: {', '.join(faults) or 'no fault bit'}"
    return c.check_expected("self_test", False, True, detail)


def _special(unit: UnitState, step: str) -> Mapping[str, Any] | None:
    found = [m for m in unit.measurements if m["step"] == step]
    return found[-1] if found else None


def _flag_check(
    name: str,
    record: Mapping[str, Any] | None,
    flag: str,
    steps: set[str],
    skipped: Mapping[str, str],
) -> c.Check:
    step = {"motion_detected": "motion", "tilt_alarm": "tilt_alarm"}[name]
    if step not in steps:
        return c.skipped(name, "not in the plan")
    if step in skipped:
        return c.skipped(name, skipped[step])
    if record is None:
        return c.failed_to_run(name, "no result")
    flags = record["measured"]["flags"]
    shown = flag in flags and "VALID" not in flags and record["measured"]["azimuth_deg"] is None
    return c.check_expected(name, shown, True, f"flags: {', '.join(flags) or 'none'}")


def unit_checks(
    unit: UnitState,
    limits: Any,
    steps: Sequence[str],
    skipped: Mapping[str, str],
    skipped_accuracy: str | None = None,
) -> list[c.Check]:
    """Every check of the plan for one unit, in the report's order; `skipped` maps a step
    the station could not run to the reason."""
    step_set = set(steps)
    if not unit.measuring:
        return _after_failed_self_test(unit, step_set)
    statistics = unit_statistics(unit, limits.rms_confidence)
    azimuth, pitch, roll = (statistics[k] for k in STATISTIC_KEYS)
    checks: list[c.Check] = [_self_test_check(unit.self_test)]

    if "power_on" in step_set:
        ttfn = unit.time_to_first_north_s
        checks.append(
            c.check_limit("time_to_first_north_s", ttfn, limits.time_to_first_north_s, "s")
            if ttfn is not None
            else c.failed_to_run("time_to_first_north_s", "no automatic power-on result")
        )
    if "orientations" in step_set:
        if azimuth["n"] == 0:
            reason = skipped_accuracy or "no valid orientation measurement"
            accuracy_names = (
                "azimuth_rms_deg",
                "azimuth_max_abs_deg",
                "azimuth_mean_deg",
                "pitch_max_abs_deg",
                "roll_max_abs_deg",
                "firmware_arithmetic_deg",
            )
            checks += [c.failed_to_run(name, reason) for name in accuracy_names]
        else:
            firmware = [
                m["error"]["firmware_arithmetic_deg"]
                for m in unit.measurements
                if m["error"]["firmware_arithmetic_deg"] is not None
            ]
            checks += [
                c.check_limit(
                    "azimuth_rms_deg",
                    azimuth["rms"],
                    limits.azimuth_rms_deg,
                    "deg",
                    upper_bound=azimuth["rms_upper_bound"],
                    detail=f"n={azimuth['n']}, {limits.rms_confidence:.0%} upper bound "
                    f"{azimuth['rms_upper_bound']:.4f} deg",
                ),
                c.check_limit(
                    "azimuth_max_abs_deg", azimuth["max_abs"], limits.azimuth_max_abs_deg, "deg"
                ),
                c.check_limit(
                    "azimuth_mean_deg",
                    azimuth["mean"],
                    limits.azimuth_mean_deg,
                    "deg",
                    absolute=True,
                ),
                c.check_limit(
                    "pitch_max_abs_deg", pitch["max_abs"], limits.pitch_max_abs_deg, "deg"
                ),
                c.check_limit("roll_max_abs_deg", roll["max_abs"], limits.roll_max_abs_deg, "deg"),
                c.check_limit(
                    "firmware_arithmetic_deg",
                    max(firmware) if firmware else None,
                    limits.firmware_arithmetic_deg,
                    "deg",
                    detail="unit's answer against ICD part C recomputed from its RAW",
                ),
            ]
    checks.append(
        _flag_check("motion_detected", _special(unit, "motion"), "MOTION", step_set, skipped)
    )
    checks.append(
        _flag_check("tilt_alarm", _special(unit, "tilt_alarm"), "TILT_EXCEEDED", step_set, skipped)
    )
    if "latitude_range" in step_set:
        answer = unit.latitude_range
        checks.append(
            c.check_expected(
                "latitude_range", answer, "PARAM_RANGE", "SET_LATITUDE out of range must be refused"
            )
            if answer is not None
            else c.failed_to_run("latitude_range", "not measured")
        )
    return checks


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


def _after_failed_self_test(unit: UnitState, steps: set[str]) -> list[c.Check]:
    """A unit whose self-test failed refuses MEASURE: its verdict is the self-test's."""
    reason = "not measured: the self-test failed (MEASURE answers SELF_TEST_FAILED)"
    checks = [_self_test_check(unit.self_test)]
    checks += [c.skipped(name, reason) for step, name in MEASURING_CHECKS if step in steps]
    if "latitude_range" in steps and unit.latitude_range is not None:
        checks.append(c.check_expected("latitude_range", unit.latitude_range, "PARAM_RANGE"))
    return checks
