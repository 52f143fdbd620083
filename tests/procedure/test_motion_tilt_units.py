"""The motion and tilt alarm steps, and several units on one table."""

from __future__ import annotations

from pathlib import Path

from bench.fakes import TableConfig, UnitConfig
from tests.procedure import harness as h


def test_motion_is_flagged_while_the_table_turns_and_the_table_is_stopped(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan())
    report = rig.report()
    motion = [m for m in h.unit_report(report)["measurements"] if m["step"] == "motion"]
    assert len(motion) == 1
    assert (
        "MOTION" in motion[0]["measured"]["flags"] and motion[0]["measured"]["azimuth_deg"] is None
    )
    assert h.check(report, "motion_detected")["outcome"] == "pass"
    assert rig.table.rate_dps is None  # STOP after the motion check


def test_the_tilt_alarm_is_flagged_beyond_fifteen_degrees(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan())
    report = rig.report()
    alarm = [m for m in h.unit_report(report)["measurements"] if m["step"] == "tilt_alarm"]
    assert [m["orientation"]["pitch_deg"] for m in alarm] == [20.0]
    assert "TILT_EXCEEDED" in alarm[0]["measured"]["flags"]
    assert h.check(report, "tilt_alarm")["outcome"] == "pass"


def test_a_tilt_alarm_not_raised_fails(run_dir: Path):
    # A table whose tilt stops at 12 deg: the unit (ICD A.5: valid up to 15 deg) sees 12,
    # not the plan's 20, and gives a VALID result, so the alarm was not shown.
    table = TableConfig(tilt_stops_at_deg=12.0)
    report = h.run_plan(run_dir, h.plan(), table=table).report()
    alarm = [m for m in h.unit_report(report)["measurements"] if m["step"] == "tilt_alarm"]
    assert "VALID" in alarm[0]["measured"]["flags"]
    assert h.check(report, "tilt_alarm")["outcome"] == "fail"


def test_two_units_on_one_table_each_judged_against_its_own_slot(run_dir: Path):
    units = (UnitConfig(serial="A-1", seed=1), UnitConfig(serial="B-2", seed=2))
    rig = h.run_plan(run_dir, h.plan(), *units, slot_offsets_deg=[0.0, 90.0])
    report = rig.report()
    assert report["verdict"] == "pass"
    first, second = h.orientation_records(report, 0), h.orientation_records(report, 1)
    assert [r["orientation"] for r in first] == [r["orientation"] for r in second]
    for a, b in zip(first, second, strict=True):
        # The second unit sits turned by 90 deg on the platform: its truth is 90 deg on.
        assert abs((b["truth"]["azimuth_deg"] - a["truth"]["azimuth_deg"]) % 360 - 90) < 1e-9
        gap = b["measured"]["azimuth_deg"] - b["truth"]["azimuth_deg"]
        assert abs((gap + 180) % 360 - 180) < 0.2
    # The table moved once per orientation (both units measured there together), plus the
    # tilt alarm's move.
    assert len(rig.table.moves) == len(first) + 1
    assert [u["serial"] for u in report["units"]] == ["A-1", "B-2"]


def test_a_bad_unit_beside_a_good_one_fails_alone(run_dir: Path):
    units = (UnitConfig(serial="GOOD", seed=1), UnitConfig(serial="OFF", azimuth_bias_deg=0.25))
    report = h.run_plan(run_dir, h.plan(), *units, slot_offsets_deg=[0.0, 180.0]).report()
    assert [u["verdict"] for u in report["units"]] == ["pass", "fail"]
    assert report["verdict"] == "fail"


def test_a_unit_with_a_failed_self_test_leaves_the_other_measuring(run_dir: Path):
    units = (UnitConfig(serial="OK", seed=1), UnitConfig(serial="BAD", self_test_faults=("SPIN",)))
    rig = h.run_plan(run_dir, h.plan(), *units)
    report = rig.report()
    assert [u["verdict"] for u in report["units"]] == ["pass", "fail"]
    assert rig.units[1].calls["measure"] == 0
    assert len(h.orientation_records(report, 0)) == len(h.LEVEL_HEADINGS)
