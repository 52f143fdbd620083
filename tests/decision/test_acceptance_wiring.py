"""Which of a unit's measurements the decision judges, and the look after the last block:
against hand-built measurement records (the shapes the sequencer journals)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from bench.config.plan import load_plan
from bench.decision.rules import guarded
from bench.decision.sequential import decide
from bench.run import acceptance
from bench.run.records import MeasurementRecord
from bench.run.sequencer import table_moved
from bench.run.state import UnitState
from bench.run.verdict import unit_checks, unit_statistics

PLANS = Path(__file__).resolve().parents[2] / "fixtures" / "plans"


LEVEL = {"azimuth_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}


def record(index: int, error: float | None, flags: list[str], **marks: object) -> MeasurementRecord:
    """An orientation's record with what the decision reads; the rest is placeholder."""
    return MeasurementRecord(
        index=0,
        step="orientation",
        orientation_index=index,
        orientation=LEVEL,
        repeat=0,
        slot=0,
        serial="",
        started="",
        finished="",
        result_id=0,
        table=LEVEL,
        truth=LEVEL,
        measured={"flags": flags},
        reference=None,
        error={"azimuth_deg": error},
        predicted={},
        raw=None,
        calibration=None,
        **marks,  # type: ignore[arg-type]
    )


def test_judged_takes_the_latest_valid_still_result_per_orientation() -> None:
    measurements = [
        record(0, None, ["MOTION"], retry=0),
        record(0, 0.02, ["VALID"], retry=1),
        record(1, 0.50, ["VALID"], table_moved=True),
        record(1, 0.01, ["VALID"]),
        record(2, 0.03, ["VALID"], extra=True),
    ]
    assert acceptance.errors_of(measurements) == [0.02, 0.01]
    assert acceptance.errors_of(measurements, {1}) == [0.01]
    # The MOTION at a still table counts; a moved table's result and an extra one do not.
    assert acceptance.invalid_results(measurements) == [measurements[0]]


def test_a_series_cut_short_by_invalid_results_gets_the_fixed_sample_rule_at_the_end() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    design = acceptance.design_for(plan, 20)
    # 19 of 20 results of RMS 0.068 deg: between the test's lines at 19 (S = 0.088 deg^2,
    # pass below 0.079 (the last look's 0.645 x limit), fail above 0.118), so only the
    # fixed-sample rule can decide.
    errors = [0.068, -0.068] * 9 + [0.068]
    assert decide(errors, design, acceptance.accuracy_limits(plan)).decision == ("continue")
    entry = acceptance.look(plan, design, errors, last_block=True)
    limits = design.rule_limits(acceptance.accuracy_limits(plan))
    assert (entry.reason, entry.decision) == ("truncation", guarded(errors, limits).outcome)
    assert entry.decision == "pass"  # the 97 % bound 1.44 x 0.068 = 0.098 deg, the mean's 0.031


def test_the_shipped_plan_splits_into_five_balanced_blocks() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    blocks = acceptance.blocks_of(plan, plan.orientation_list())
    assert [len(block) for block in blocks] == [4] * 5
    assert sorted(o.azimuth_deg for o in blocks[0]) == [0, 90, 180, 270]


@pytest.mark.parametrize(
    ("after", "moved"),
    [
        ({"azimuth_deg": 90.0009, "pitch_deg": 0.0, "roll_deg": 0.0}, False),
        ({"azimuth_deg": 90.0011, "pitch_deg": 0.0, "roll_deg": 0.0}, True),
        ({"azimuth_deg": 90.0, "pitch_deg": 0.002, "roll_deg": 0.0}, True),
    ],
)
def test_a_table_that_moved_more_than_a_thousandth_of_a_degree_is_flagged(after, moved) -> None:
    before = {"azimuth_deg": 90.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    assert table_moved(before, after) is moved
    wrapped = {"azimuth_deg": 359.9995, "pitch_deg": 0.0, "roll_deg": 0.0}
    assert not table_moved({"azimuth_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}, wrapped)


def test_latitude_used_and_valid_results_checks_from_the_records() -> None:
    """The RESULT's latitude against the station's (the firmware check recomputes with the
    unit's own and cannot see a wrong one), and every invalid result named."""
    plan = load_plan(PLANS / "quick.toml")

    def full(
        index: int, error: float | None, flags: list[str], latitude: float
    ) -> MeasurementRecord:
        m = record(index, error, flags)
        return replace(
            m,
            measured={**m.measured, "latitude_deg": latitude},
            error={**m.error, "pitch_deg": 0.0, "roll_deg": 0.0, "firmware_arithmetic_deg": 1e-6},
        )

    unit = UnitState(0, "pty")
    unit.measurements = [
        full(0, 0.01, ["VALID"], 31.2),
        full(1, None, ["MOTION"], 31.2),
        full(1, -0.01, ["VALID"], 31.2),
        full(2, 0.02, ["VALID"], 31.25),  # a unit that used another latitude here
    ]
    statistics = unit_statistics(unit, plan.limits.rms_confidence)
    checks = {c.name: c for c in unit_checks(unit, statistics, plan, 31.2, plan.steps, {})}
    latitude = checks["latitude_used_deg"]
    assert latitude.outcome == "fail" and latitude.value == pytest.approx(0.05)
    valid = checks["valid_results"]
    assert (valid.outcome, valid.value) == ("fail", 1)
    assert "orientation 1: MOTION" in valid.detail
    assert statistics["azimuth_deg"]["n"] == statistics["pitch_deg"]["n"] == 3


def test_unit_path_stops_at_the_look_whose_block_held_an_invalid_result() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    design = acceptance.design_for(plan, 20)
    small = [0.01, -0.01, 0.02, -0.02]
    measurements = [record(i, e, ["VALID"]) for i, e in enumerate(small)]
    measurements += [record(4, None, ["MOTION"]), record(4, 0.01, ["VALID"], retry=1)]
    measurements += [record(i, e, ["VALID"]) for i, e in zip(range(5, 8), small, strict=False)]
    blocks = [{0, 1, 2, 3}, {4, 5, 6, 7}]
    path, stopped = acceptance.unit_path(plan, design, measurements, blocks, last=False)
    # Four results cannot pass (the pass line at 4 is below zero); the second block's MOTION
    # fails the unit there, whatever its errors say.
    assert [(e.orientations, e.decision) for e in path] == [(4, "continue"), (8, "fail")]
    assert stopped == {"after": 8, "reason": "invalid_results", "decision": "fail"}
    fixed = plan.model_copy(
        update={"decision": plan.decision.model_copy(update={"sequential": False})}
    )
    path, stopped = acceptance.unit_path(fixed, design, measurements, [set(range(8))], last=True)
    assert path == [] and stopped == {"after": 8, "reason": "invalid_results", "decision": "fail"}
