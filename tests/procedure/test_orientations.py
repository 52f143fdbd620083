"""The orientations step with the sequential decision, invalid results and a table that moved;
the verdict rules. Truths: the fake unit's configured error and noise, and the rules'
definitions recomputed here from the report's errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from bench.fakes import Fault, TableConfig, UnitConfig
from bench.run.checks import exit_code
from tests.procedure import harness as h

# 24 level headings, 15 deg apart: six balanced blocks of four.
MANY = [{"azimuth_deg": float(a)} for a in range(0, 360, 15)]
GOOD = UnitConfig(arw_dpsh=h.arw_for_azimuth_sigma(0.02))
OFF = UnitConfig(azimuth_bias_deg=0.25)


def errors(report: dict, slot: int = 0) -> list[float]:
    return [
        r["error"]["azimuth_deg"]
        for r in h.orientation_records(report, slot)
        if "VALID" in r["measured"]["flags"] and not r.get("table_moved")
    ]


def at_first_invalid(report: dict) -> list[dict]:
    """The results at the orientation of the unit's first result without VALID."""
    records = h.orientation_records(report)
    where = h.place(next(r for r in records if "VALID" not in r["measured"]["flags"]))
    return [r for r in records if h.place(r) == where]


def test_a_good_unit_passes_early(run_dir: Path):
    rig = h.run_plan(run_dir, h.plan(orientations=MANY), GOOD)
    report = rig.report()
    stopped = h.unit_report(report)["decision"]["stopped"]
    assert stopped["decision"] == "pass" and stopped["reason"] != "truncation"
    assert len(h.orientation_records(report)) == stopped["after"] < len(MANY)
    assert len(rig.table.moves) < len(MANY)
    assert report["verdict"] == "pass"


def test_the_errors_are_the_configured_noise(run_dir: Path):
    # A unit with azimuth sigma 0.02 deg over the whole list (not sequential): the RMS of its
    # 24 errors lies within the chi-square 99.9 % interval of that sigma.
    the_plan = h.plan(orientations=MANY, decision={"sequential": False})
    found = errors(h.run_plan(run_dir, the_plan, GOOD).report())
    n = len(found)
    assert n == len(MANY)
    rms = math.sqrt(np.mean(np.square(found)))
    low, high = (0.02 * math.sqrt(stats.chi2.ppf(q, n) / n) for q in (0.0005, 0.9995))
    assert low < rms < high


def test_a_unit_a_quarter_degree_off_fails_early(run_dir: Path):
    report = h.run_plan(run_dir, h.plan(orientations=MANY), OFF).report()
    stopped = h.unit_report(report)["decision"]["stopped"]
    assert stopped["decision"] == "fail" and stopped["after"] < len(MANY)
    found = errors(report)
    # Its mean error is the configured 0.25 deg, within 4 sigma of the mean of its noise.
    assert abs(np.mean(found) - 0.25) < 4 * 0.035 / math.sqrt(len(found))
    assert h.check(report, "azimuth_mean_deg")["outcome"] == "fail"
    assert report["verdict"] == "fail"


def test_an_error_beyond_the_max_limit_fails_at_once(run_dir: Path):
    # 0.4 deg off, beyond azimuth_max_abs_deg 0.3: the first result decides, inside its block.
    rig = h.run_plan(run_dir, h.plan(orientations=MANY), UnitConfig(azimuth_bias_deg=0.4))
    report = rig.report()
    stopped = h.unit_report(report)["decision"]["stopped"]
    assert (stopped["decision"], stopped["after"]) == ("fail", 1)
    assert len(h.orientation_records(report)) == 1
    assert h.check(report, "azimuth_max_abs_deg")["outcome"] == "fail"


def test_an_invalid_result_is_measured_again_and_counts_against_the_unit(run_dir: Path):
    # The first MEASURE (the second orientation: the first is the automatic result) comes
    # back MOTION at a still table.
    unit = UnitConfig(faults=(Fault("measure", 1, "invalid"),))
    report = h.run_plan(run_dir, h.plan(), unit).report()
    there = at_first_invalid(report)
    assert [r["retry"] for r in there] == [0, 1]
    assert (
        "VALID" not in there[0]["measured"]["flags"] and "MOTION" in there[0]["measured"]["flags"]
    )
    assert "VALID" in there[1]["measured"]["flags"]
    found = h.check(report, "valid_results")
    assert (found["value"], found["outcome"]) == (1, "fail")
    assert "orientation 1: MOTION" in found["detail"]
    # The statistics stay complete: every orientation measured has its valid result (the
    # invalid result fails the unit at the block's look, so it is decided after the block).
    measured = {h.place(r) for r in h.orientation_records(report)}
    assert len(errors(report)) == len(measured) == 4


def test_invalid_results_within_the_plans_allowance_pass(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 1, "invalid"),))
    report = h.run_plan(run_dir, h.plan(limits={"invalid_results": 1}), unit).report()
    assert h.check(report, "valid_results")["outcome"] == "pass"
    assert report["verdict"] == "pass"


def test_invalid_retries_are_bounded_by_the_plan(run_dir: Path):
    unit = UnitConfig(faults=(Fault("measure", 1, "invalid"), Fault("measure", 2, "invalid")))
    the_plan = h.plan(decision={"invalid_retries": 1, "sequential": False})
    report = h.run_plan(run_dir, the_plan, unit).report()
    there = at_first_invalid(report)
    assert len(there) == 2  # the result and one retry, both invalid: no third try
    assert not any("VALID" in r["measured"]["flags"] for r in there)
    assert h.check(report, "valid_results")["value"] == 2
    assert report["verdict"] == "fail"


def test_a_table_that_moved_during_a_measurement_is_measured_again(run_dir: Path):
    # Move 1 is to the first orientation (power-on); move 2 the next orientation's.
    rig = h.run_plan(run_dir, h.plan(), table=TableConfig(creep_at_moves=frozenset({2})))
    report = rig.report()
    records = h.orientation_records(report)
    where = h.place(next(r for r in records if r.get("table_moved")))
    there = [r for r in records if h.place(r) == where]
    assert [r["table_moved"] for r in there] == [True, False]
    assert rig.table.moves[1] == rig.table.moves[2]  # the table went there again
    # Not the unit's fault: no invalid result, and the judged error is the repeat's.
    assert h.check(report, "valid_results")["value"] == 0
    assert report["verdict"] == "pass"


def test_a_table_that_keeps_moving_ends_the_run(run_dir: Path):
    table = TableConfig(creep_at_moves=frozenset({2, 3, 4}))
    rig = h.run_plan(run_dir, h.plan(), table=table)
    report = rig.report()
    assert report["verdict"] == "error" and "moved during 3 measurements" in report["error"]
    assert rig.table.rate_dps is None and rig.table.stops >= 1


def _rms_and_bound(found: list[float], confidence: float) -> tuple[float, float]:
    """The RMS and its one-sided chi-square upper bound (n degrees of freedom)."""
    n = len(found)
    rms = math.sqrt(np.mean(np.square(found)))
    return rms, rms * math.sqrt(n / stats.chi2.ppf(1 - confidence, n))


@pytest.mark.parametrize("rule", ["guarded", "simple"])
def test_a_unit_near_the_limit_is_accepted_only_by_the_simple_rule(run_dir: Path, rule: str):
    # Azimuth sigma 0.085 deg against the 0.1 deg RMS limit, the whole list of 24.
    unit = UnitConfig(arw_dpsh=h.arw_for_azimuth_sigma(0.085), seed=0)
    the_plan = h.plan(orientations=MANY, decision={"rule": rule, "sequential": False})
    report = h.run_plan(run_dir, the_plan, unit).report()
    rms, bound = _rms_and_bound(errors(report), 0.90)
    assert rms <= 0.1 < bound  # this seed's sample: within the limit, not proven within it
    found = h.check(report, "azimuth_rms_deg")
    if rule == "guarded":
        assert found["outcome"] == "marginal" and report["verdict"] == "marginal"
        assert exit_code(report["verdict"]) == 1  # marginal is not accepted
    else:
        assert found["outcome"] == "pass" and report["verdict"] == "pass"


def test_tilted_orientations_are_skipped_on_a_table_without_tilt_axes(run_dir: Path):
    tilted = [*h.BASE_PLAN["orientations"], {"azimuth_deg": 30.0, "pitch_deg": 10.0}]
    table = TableConfig(axes=("azimuth",))
    report = h.run_plan(run_dir, h.plan(orientations=tilted), table=table).report()
    skipped = {item["what"]: item["reason"] for item in report["skipped"]}
    assert any(what.startswith("orientation 8") for what in skipped)
    assert skipped["tilt_alarm"] == "the table has no tilt axes"
    assert h.check(report, "tilt_alarm")["outcome"] == "skipped"
    assert all(r["orientation"]["pitch_deg"] == 0 for r in h.orientation_records(report))


def test_tilted_orientations_keep_the_truth_of_the_table(run_dir: Path):
    # The tilted results' pitch and roll errors are the unit's noise only (the fake's case
    # attitude and the bench's truth are composed independently: physics against geometry).
    tilted = [{"azimuth_deg": 30.0, "pitch_deg": 10.0}, {"azimuth_deg": 120.0, "roll_deg": 10.0}]
    the_plan = h.plan(orientations=tilted, decision={"sequential": False})
    report = h.run_plan(run_dir, the_plan).report()
    for record in h.orientation_records(report):
        assert abs(record["error"]["pitch_deg"]) < 0.01
        assert abs(record["error"]["roll_deg"]) < 0.01
    assert h.check(report, "pitch_max_abs_deg")["outcome"] == "pass"
    assert h.check(report, "roll_max_abs_deg")["outcome"] == "pass"
