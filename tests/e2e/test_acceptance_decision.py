"""The acceptance decision end to end: early stops, the rule, invalid results, over ptys and
Modbus TCP. The truth is the emulator's profile: a mounting error the stored calibration does
not know, a motion detector that fires at chosen results, noise set near the limit."""

from __future__ import annotations

from pathlib import Path

import pytest
from e2e_helpers import UNITS, check

pytestmark = pytest.mark.e2e

GOOD = (UNITS / "good.toml").read_text()
LEVEL = "\n".join(f"  {{ azimuth_deg = {heading} }}," for heading in range(0, 360, 45))


def profile(tmp_path: Path, name: str, old: str, new: str) -> Path:
    assert old in GOOD
    path = tmp_path / f"{name}.toml"
    path.write_text(GOOD.replace(old, new))
    return path


def plan(tmp_path: Path, name: str, decision: str) -> Path:
    """Eight level headings at the unit's default 50 s, power-on and orientations only."""
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'schema = "northbench.plan/1"\nname = "{name}"\nsample_s = 50\n'
        f'steps = ["power_on", "orientations"]\norientations = [\n{LEVEL}\n]\n'
        f"[decision]\n{decision}\n"
    )
    return path


def orientation_results(report: dict) -> list[dict]:
    return [m for m in report["units"][0]["measurements"] if m["step"] == "orientation"]


def test_unit_a_quarter_degree_off_fails_early(bench_run, tmp_path):
    # The stored mu is 0.25 deg from the true one: every azimuth is off by about 0.25 deg.
    stored = "[calibration]\neta_deg = 0.12\nmu_deg = -0.35"
    off = profile(tmp_path, "off", stored, "[calibration]\neta_deg = 0.12\nmu_deg = -0.10")
    code, report, _ = bench_run("--profile", str(off))
    assert code == 1 and report["verdict"] == "fail"
    decision = report["units"][0]["decision"]
    assert decision["stopped"]["decision"] == "fail"
    assert decision["stopped"]["after"] == 4  # the first look: far beyond the fail line
    assert len(orientation_results(report)) == 4  # the table went no further
    mean = check(report, 0, "azimuth_mean_deg")
    assert mean["outcome"] == "fail" and abs(abs(mean["value"]) - 0.25) < 0.05


def test_motion_at_still_orientations_fails_valid_results_though_retries_succeed(
    bench_run, tmp_path
):
    # Result 1 is the automatic one at power-on; 3 and 5 are orientation results.
    flaky = profile(tmp_path, "flaky", "[faults]", "[faults]\nmotion_at_results = [3, 5]")
    code, report, _ = bench_run("--profile", str(flaky))
    assert code == 1 and report["verdict"] == "fail"
    results = orientation_results(report)
    invalid = [m for m in results if "VALID" not in m["measured"]["flags"]]
    assert [m["result_id"] for m in invalid] == [3, 5]
    assert all("MOTION" in m["measured"]["flags"] for m in invalid)
    # Each was measured again at once, and the retry was valid: statistics stay complete.
    for m in invalid:
        retry = next(r for r in results if r["result_id"] == m["result_id"] + 1)
        assert retry["orientation_index"] == m["orientation_index"] and retry["retry"] == 1
        assert "VALID" in retry["measured"]["flags"]
    valid = check(report, 0, "valid_results")
    assert valid["outcome"] == "fail" and valid["value"] == 2
    assert "MOTION" in valid["detail"]
    assert report["units"][0]["statistics"]["azimuth_deg"]["n"] == len(results) - 2
    assert report["units"][0]["decision"]["stopped"]["reason"] == "invalid_results"


def test_noisy_unit_near_the_limit_is_not_accepted_unless_proven(bench_run, tmp_path):
    # About 0.08 deg of noise against the 0.1 deg limit: over eight results its estimate is
    # within the limit, its 90 % bound (1.5 x the estimate) is not.
    noisy = profile(tmp_path, "noisy", "arw_dpsh = 0.0007", "arw_dpsh = 0.003")
    seed = ("--seed", "3")
    fixed = 'rule = "simple"\nsequential = false'
    simple_plan = str(plan(tmp_path, "s", fixed))
    code, simple, _ = bench_run("--profile", str(noisy), *seed, plan=simple_plan)
    rms = check(simple, 0, "azimuth_rms_deg")
    assert code == 0 and rms["outcome"] == "pass", rms
    assert "consumer's risk" in rms["detail"]
    guarded = 'rule = "guarded"\nsequential = false'
    code, report, _ = bench_run(
        "--profile", str(noisy), *seed, plan=str(plan(tmp_path, "g", guarded))
    )
    rms = check(report, 0, "azimuth_rms_deg")
    assert rms["value"] == pytest.approx(check(simple, 0, "azimuth_rms_deg")["value"])
    bound = float(rms["detail"].split("upper bound ")[1].split()[0])
    assert bound > rms["limit"] >= rms["value"]
    assert rms["outcome"] == "marginal" and report["verdict"] == "marginal"
    assert code == 1


def test_the_table_goes_on_while_a_unit_is_undecided_and_marks_the_decided_ones_extra(
    bench_run, tmp_path
):
    stored = "[calibration]\neta_deg = 0.12\nmu_deg = -0.35"
    off = profile(tmp_path, "off", stored, "[calibration]\neta_deg = 0.12\nmu_deg = -0.10")
    code, report, _ = bench_run("--profile", str(off), "--profile", str(UNITS / "good.toml"))
    assert code == 1
    by_slot = {unit["slot"]: unit for unit in report["units"]}
    bad, good = by_slot[0], by_slot[1]
    assert (bad["verdict"], good["verdict"]) == ("fail", "pass")
    assert bad["decision"]["stopped"]["after"] == 4
    assert good["decision"]["stopped"]["after"] == 8  # the batch ends with the last decision
    bad_results = [m for m in bad["measurements"] if m["step"] == "orientation"]
    good_results = [m for m in good["measurements"] if m["step"] == "orientation"]
    assert len(bad_results) == len(good_results) == 8
    assert [bool(m["extra"]) for m in bad_results] == [False] * 4 + [True] * 4
    assert not any(m["extra"] for m in good_results)
    # The extra results are recorded but change nothing: the statistics are the first four.
    assert bad["statistics"]["azimuth_deg"]["n"] == 4
    assert len(bad["decision"]["path"]) == 1


def test_an_error_beyond_the_max_limit_fails_at_once_inside_a_block(bench_run, tmp_path):
    # Half a degree off: the first result (the automatic one, at the first heading) is
    # beyond the 0.3 deg max limit, and the table does not go on.
    stored = "[calibration]\neta_deg = 0.12\nmu_deg = -0.35"
    off = profile(tmp_path, "far", stored, "[calibration]\neta_deg = 0.12\nmu_deg = 0.15")
    code, report, _ = bench_run("--profile", str(off))
    assert code == 1
    decision = report["units"][0]["decision"]
    assert decision["stopped"] == {"after": 1, "reason": "max_abs", "decision": "fail"}
    assert len(orientation_results(report)) == 1
    assert check(report, 0, "azimuth_max_abs_deg")["outcome"] == "fail"
