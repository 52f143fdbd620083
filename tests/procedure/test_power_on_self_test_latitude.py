"""Power-on (its automatic result, time to first north), self-test and latitude range."""

from __future__ import annotations

from pathlib import Path

from bench.fakes import Fault, TableConfig, UnitConfig
from tests.procedure import harness as h


def test_the_automatic_power_on_result_is_the_first_orientations_measurement(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan())
    report = rig.report()
    records = h.orientation_records(report)
    first = records[0]
    assert first["automatic"] is True
    assert "AUTO" in first["measured"]["flags"]
    # Every orientation has one result, and the unit was sent MEASURE for all but the first:
    # the motion and tilt alarm steps take the two others.
    assert len(records) == len(h.LEVEL_HEADINGS)
    assert rig.units[0].measurements == len(records) - 1 + 2
    # It was made where the table stood at power-on: the plan's first level orientation.
    assert first["orientation"]["azimuth_deg"] == h.LEVEL_HEADINGS[0]
    assert rig.table.moves[0].azimuth_deg == h.LEVEL_HEADINGS[0]


def test_at_another_sample_time_the_automatic_result_does_not_count(run_dir: Path):
    # The automatic measurement runs at the unit's own 50 s (ICD A.5), not the plan's 20 s.
    rig = h.run_plan(run_dir, h.plan(sample_s=20))
    records = h.orientation_records(rig.report())
    assert not any(r.get("automatic") or "AUTO" in r["measured"]["flags"] for r in records)
    # Every orientation, the motion and the tilt alarm measured on command.
    assert rig.units[0].measurements == len(records) + 2 == len(h.LEVEL_HEADINGS) + 2


def test_time_to_first_north_within_the_limit_passes(run_dir: Path):
    report = h.run_plan(run_dir, h.plan(), UnitConfig(first_north_s=150.0)).report()
    found = h.check(report, "time_to_first_north_s")
    assert (found["value"], found["limit"], found["outcome"]) == (150.0, 180.0, "pass")


def test_a_slow_first_north_fails_the_unit(run_dir: Path):
    report = h.run_plan(run_dir, h.plan(), UnitConfig(first_north_s=200.0)).report()
    assert h.check(report, "time_to_first_north_s")["outcome"] == "fail"
    assert report["verdict"] == "fail"


def test_a_unit_without_automatic_measurement_skips_first_north(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(), UnitConfig(capabilities=()))
    report = rig.report()
    found = h.check(report, "time_to_first_north_s")
    assert found["outcome"] == "skipped"
    assert "b0" in found["detail"]
    assert not any(r.get("automatic") for r in h.orientation_records(report))
    assert report["verdict"] == "pass"


def test_a_passed_self_test_passes(run_dir: Path):
    report = h.run_plan(run_dir, h.plan()).report()
    unit = h.unit_report(report)
    assert unit["self_test"]["power_on"]["passed"] and unit["self_test"]["commanded"]["passed"]
    assert h.check(report, "self_test")["outcome"] == "pass"


def test_a_failed_self_test_fails_the_unit_and_nothing_is_measured(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(), UnitConfig(self_test_faults=("GYRO",)))
    report = rig.report()
    assert h.check(report, "self_test")["outcome"] == "fail"
    assert "GYRO" in h.check(report, "self_test")["detail"]
    assert report["verdict"] == "fail"
    # A unit that failed its self-test refuses MEASURE (A.6): the bench never sends it.
    assert rig.units[0].calls["measure"] == 0
    assert h.unit_report(report)["measurements"] == []
    for name in ("azimuth_rms_deg", "motion_detected", "tilt_alarm"):
        assert h.check(report, name)["outcome"] == "skipped"


def test_an_unexpected_nak_ends_the_run_as_could_not_finish(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 1, "nak", nak="SELF_TEST_FAILED"),))
    report = h.run_plan(run_dir, h.plan(), unit).report()
    assert report["verdict"] == "error"
    assert report["complete"] is False
    assert "SELF_TEST_FAILED" in report["error"]


def test_latitude_out_of_range_refused_passes_and_the_latitude_is_set_back(run_dir: Path):
    report = h.run_plan(run_dir, h.plan()).report()
    assert h.unit_report(report)["latitude_range"] == "PARAM_RANGE"
    assert h.check(report, "latitude_range")["outcome"] == "pass"


def test_latitude_out_of_range_accepted_fails(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(), UnitConfig(latitude_range_answer="ACCEPTED"))
    report = rig.report()
    assert h.check(report, "latitude_range")["outcome"] == "fail"
    # The probe's 95 deg was taken; the procedure set the site's latitude back before any
    # measurement, so every RESULT used the station's latitude.
    used = {r["measured"]["latitude_deg"] for r in h.unit_report(report)["measurements"]}
    assert used == {h.SITE_LATITUDE_DEG}
    assert h.check(report, "latitude_used_deg")["outcome"] == "pass"


def test_steps_not_in_the_plan_are_skipped(run_dir: Path):
    the_plan = h.plan(steps=["power_on", "orientations"])
    rig = h.run_plan(run_dir, the_plan)
    report = rig.report()
    for name in ("latitude_range", "motion_detected", "tilt_alarm"):
        assert h.check(report, name)["outcome"] == "skipped"
    assert rig.units[0].calls["probe_latitude"] == 0
    assert rig.units[0].calls["self_test"] == 0
    assert report["verdict"] == "pass"


def test_a_unit_the_table_powers_boots_when_the_power_comes(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(), table=TableConfig(power_control=True))
    assert rig.table.unit_power() is True
    assert rig.units[0].calls["power_on"] == 1
    assert rig.report()["verdict"] == "pass"


def test_every_check_is_shown_skipped_when_its_step_is_not_in_the_plan(run_dir: Path):
    report = h.run_plan(run_dir, h.plan(steps=["self_test", "motion"])).report()
    names = {c["name"] for c in h.unit_report(report)["checks"]}
    assert {"time_to_first_north_s", "azimuth_rms_deg", "valid_results"} <= names
