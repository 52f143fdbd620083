"""Self-test: SELF_TEST commanded once per unit; a unit that fails it measures no more."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from bench.run import checks as c
from bench.run.steps.base import CheckSpec, Judging, Missing, Step

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer, UnitSession


def run(seq: Sequencer) -> None:
    pending = [s for s in seq.sessions if "commanded" not in seq.unit(s.slot).self_test]

    def commanded(session: UnitSession) -> None:
        report, _ = seq.through_lost_operations(session, "self-test", session.driver.self_test)
        unit = seq.unit(session.slot)
        seq.record(
            "unit",
            slot=session.slot,
            fields={
                "self_test": {**unit.self_test, "commanded": report},
                "measuring": unit.measuring and report["passed"],
            },
        )
        if not report["passed"]:
            seq.unit_event(
                session.slot, "self_test", f"failed: {', '.join(report['faults'])}", "error"
            )

    if pending:  # a resumed run keeps the self-test it made
        seq.each_unit(commanded, pending)


# Judged whatever the plan: the power-on's report counts as well as the commanded one.
CHECKS = (
    CheckSpec(
        "self_test",
        "",
        "==",
        None,
        "every self-test report received (power-on and commanded) passed",
        needs_measuring=False,
    ),
)


def self_test_check(self_test: Mapping[str, Any], missing: Missing) -> c.Check:
    reports = {name: report for name, report in self_test.items() if report is not None}
    if not reports:
        return missing("self_test", "no self-test report received")
    failed = {name: r for name, r in reports.items() if not r["passed"]}
    if not failed:
        return c.check_expected("self_test", True, True, "power-on and commanded reports")
    faults = sorted({fault for report in failed.values() for fault in report["faults"]})
    detail = f"{', '.join(sorted(failed))} self-test failed: {', '.join(faults) or 'no fault bit'}"
    return c.check_expected("self_test", False, True, detail)


def judge(j: Judging) -> list[c.Check]:
    return [self_test_check(j.unit.self_test, j.missing)]


STEP = Step("self_test", run, checks=CHECKS, judge=judge, judged_always=True)
