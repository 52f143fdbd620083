"""Reboot and lost-operation recovery, and resume after a table fault."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from bench.fakes import Fault, TableConfig, UnitConfig
from tests.procedure import harness as h


def test_a_reboot_during_a_measurement_is_repeated(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 2, "reboot", stands_in=False),))
    rig = h.run_plan(run_dir, h.plan(), unit)
    report = rig.report()
    assert report["verdict"] == "pass"
    unit_report = h.unit_report(report)
    assert len(unit_report["boot_ids"]) == 2  # the power-on's boot and the reboot's
    assert event_texts(report, "recovered") == ["orientation repeated"]
    repeated = [r for r in h.orientation_records(report) if r["attempts"] == 2]
    assert len(repeated) == 1 and "AUTO" not in repeated[0]["measured"]["flags"]
    # Nothing measured twice; the lost MEASURE was sent again after the unit was set up.
    assert Counter(map(h.place, unit_report["measurements"])).most_common(1)[0][1] == 1
    assert rig.units[0].calls["reestablish"] == 1


def test_after_a_reboot_the_automatic_measurement_stands_in(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 2, "reboot", stands_in=True),))
    rig = h.run_plan(run_dir, h.plan(), unit)
    report = rig.report()
    assert event_texts(report, "recovered") == ["orientation taken from the automatic result"]
    stood_in = [r for r in h.orientation_records(report) if r["attempts"] == 2]
    assert len(stood_in) == 1 and "AUTO" in stood_in[0]["measured"]["flags"]
    # MEASURE was not sent again for it: one fewer MEASURE than results measured on command.
    commanded = [
        m for m in h.unit_report(report)["measurements"] if "AUTO" not in m["measured"]["flags"]
    ]
    assert rig.units[0].measurements == len(commanded)
    assert report["verdict"] == "pass"


def test_a_plan_that_aborts_the_automatic_measurement_repeats(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 2, "reboot", stands_in=True),))
    report = h.run_plan(run_dir, h.plan(after_reboot="abort"), unit).report()
    assert event_texts(report, "recovered") == ["orientation repeated"]


def test_a_lost_operation_is_repeated_after_the_link_is_back(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 3, "lost"),))
    rig = h.run_plan(run_dir, h.plan(), unit)
    report = rig.report()
    link = [e for e in h.unit_report(report)["events"] if e["kind"] == "link"]
    assert len(link) == 1 and link[0]["downtime_wall_s"] == 0.5
    assert event_texts(report, "recovered") == ["orientation repeated"]
    assert len(h.unit_report(report)["boot_ids"]) == 1  # the unit itself did not reboot
    assert report["verdict"] == "pass"


def test_a_reboot_during_power_on_powers_on_again(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(), UnitConfig(faults=(Fault("power_on", 1, "reboot"),)))
    report = rig.report()
    assert rig.units[0].calls["power_on"] == 2
    assert "reboot" in h.event_kinds(report)
    assert h.check(report, "time_to_first_north_s")["outcome"] == "pass"
    assert report["verdict"] == "pass"


def test_a_lost_automatic_result_leaves_the_orientation_to_be_measured(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(), UnitConfig(faults=(Fault("outcome_of", 1, "lost"),)))
    report = rig.report()
    first = h.orientation_records(report)[0]
    assert not first.get("automatic") and "AUTO" not in first["measured"]["flags"]
    assert report["verdict"] == "pass"


def test_a_unit_lost_three_times_in_a_row_ends_the_run(run_dir: Path):
    faults = tuple(Fault("measure", n, "lost") for n in (1, 2, 3))
    report = h.run_plan(run_dir, h.plan(), UnitConfig(faults=faults)).report()
    assert report["verdict"] == "error" and report["complete"] is False
    assert "lost 3 times in a row" in report["error"]
    # What the run did not reach is the bench's error, not the unit's failure.
    assert h.check(report, "motion_detected")["outcome"] == "error"
    assert "run ended early" in h.check(report, "motion_detected")["detail"]


def test_a_run_cut_by_a_table_fault_resumes_to_the_same_verdict(run_dir: Path):
    the_plan = h.plan()
    unit = UnitConfig(seed=5)
    cut = h.run_plan(run_dir, the_plan, unit, table=TableConfig(fail_at_move=4))
    first = cut.report()
    assert first["verdict"] == "error" and "fault at move 4" in first["error"]
    assert cut.table.stops >= 1
    before = [h.place(r) for r in h.unit_report(first)["measurements"]]
    assert before  # something was measured and journalled before the fault

    resumed = h.run_plan(run_dir, the_plan, UnitConfig(seed=6))
    report = resumed.report()
    keys = [h.place(r) for r in h.unit_report(report)["measurements"]]
    assert keys[: len(before)] == before
    assert len(keys) == len(set(keys))  # nothing measured twice
    assert resumed.units[0].calls["power_on"] == 0  # the power-on it had is kept
    assert resumed.units[0].calls["reestablish"] == 1
    assert resumed.units[0].measurements == len(keys) - len(before)

    whole = h.run_plan(run_dir / "whole", the_plan, unit).report()
    assert report["verdict"] == whole["verdict"] == "pass"
    assert report["complete"] is True
    assert sorted(keys) == sorted(h.place(r) for r in h.unit_report(whole)["measurements"])


def event_texts(report: dict, kind: str) -> list[str]:
    """What each event of `kind` says after its "; " (for "recovered": what was done)."""
    return [
        e["detail"].split("; ", 1)[1] for e in h.unit_report(report)["events"] if e["kind"] == kind
    ]
