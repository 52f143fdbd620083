"""The acceptance run end to end: verdicts for each shipped profile, the truth behind them.

The emulator knows the truth (its table's attitude and the profile's parameters), and the
reference model predicts the unit's answer from it; these tests check the bench's verdicts
and numbers against that, over real ptys and a real Modbus TCP server.
"""

from __future__ import annotations

import pytest
from e2e_helpers import PLANS, STATIONS, UNITS, check

from tests.reliability.bench_setup import at_high_time_scale

pytestmark = pytest.mark.e2e


def test_good_unit_passes_with_every_check(bench_run):
    code, report, run_dir = bench_run("--profile", str(UNITS / "good.toml"))
    assert code == 0, report["units"][0]["checks"]
    assert report["verdict"] == "pass"
    unit = report["units"][0]
    names = {c["name"] for c in unit["checks"]}
    assert {
        "self_test",
        "time_to_first_north_s",
        "azimuth_rms_deg",
        "azimuth_max_abs_deg",
        "azimuth_mean_deg",
        "pitch_max_abs_deg",
        "roll_max_abs_deg",
        "firmware_arithmetic_deg",
        "motion_detected",
        "tilt_alarm",
        "latitude_range",
        "valid_results",
        "latitude_used_deg",
    } <= names
    # The shipped plan is sequential: a good unit (0.035 deg against a 0.1 deg limit) is
    # proven good before the plan's 20 orientations, and the report shows how.
    decision = unit["decision"]
    assert decision["rule"] == "guarded" and decision["sequential"]
    assert decision["stopped"]["decision"] == "pass"
    assert decision["stopped"]["reason"] == "rms_good"
    orientations = [m for m in unit["measurements"] if m["step"] == "orientation"]
    assert 8 <= len(orientations) == decision["stopped"]["after"] < 20
    looks = decision["path"]
    assert [look["orientations"] for look in looks] == list(range(4, len(orientations) + 1, 4))
    assert [look["decision"] for look in looks] == ["continue"] * (len(looks) - 1) + ["pass"]
    last = looks[-1]
    assert last["sum_sq_deg2"] <= last["pass_below_deg2"]
    assert sum(m["error"]["azimuth_deg"] ** 2 for m in orientations) == pytest.approx(
        last["sum_sq_deg2"]
    )
    # The automatic power-on measurement, taken with the table at the first orientation,
    # counts as that orientation's: the table went there before the unit was powered.
    first = orientations[0]
    assert first.get("automatic") and first["orientation_index"] == 0
    assert "AUTO" in first["measured"]["flags"]
    assert first["result_id"] == min(m["result_id"] for m in unit["measurements"])
    assert sum(bool(m.get("automatic")) for m in unit["measurements"]) == 1
    # The HTML shows the path: a table row and a plotted point per look.
    html = (run_dir / "report.html").read_text()
    path_table = html.split('<table class="decision-path">')[1].split("</table>")[0]
    assert path_table.count("<tr>") == len(looks) + 1  # and the header
    plot = html[html.index("sequential test after each block") :]
    plot = plot[: plot.index("</svg>")]
    assert plot.count('class="point"') == len(looks)
    for m in orientations:
        # Each azimuth error lies within 5 predicted sigmas of the predicted mean: the
        # prediction comes from the model and the plan's unit spec, not from the unit's answer.
        predicted = m["predicted"]
        assert predicted["sigma_deg"] > 0
        assert abs(m["error"]["azimuth_deg"] - predicted["mean_deg"]) <= 5 * predicted["sigma_deg"]
        # The unit computes in float32, the bench in float64: a tiny, non-zero difference.
        assert 0 <= m["error"]["firmware_arithmetic_deg"] < 1e-3
    # Time to first north: power-on to READY is 60 s, then 50 + 6 + 50 s and computing.
    assert 160 <= unit["time_to_first_north_s"] <= 180
    assert (run_dir / "capture-slot0.nbcap").is_file()


def test_drifty_unit_fails_on_azimuth_rms(bench_run):
    code, report, _ = bench_run("--profile", str(UNITS / "drifty.toml"))
    assert code == 1
    assert check(report, 0, "azimuth_rms_deg")["outcome"] == "fail"
    assert check(report, 0, "self_test")["outcome"] == "pass"


def test_bad_index_unit_fails_on_azimuth(bench_run):
    code, report, _ = bench_run("--profile", str(UNITS / "bad-index.toml"))
    assert code == 1
    azimuth = [check(report, 0, n)["outcome"] for n in ("azimuth_rms_deg", "azimuth_mean_deg")]
    assert "fail" in azimuth


def test_selftest_fail_unit_fails_on_self_test_with_the_fault_named(bench_run):
    code, report, _ = bench_run("--profile", str(UNITS / "selftest-fail.toml"), plan="quick.toml")
    assert code == 1
    self_test = check(report, 0, "self_test")
    assert self_test["outcome"] == "fail"
    assert "REBALANCE" in self_test["detail"]


def test_four_units_on_one_table_each_get_their_own_verdict(bench_run, tmp_path):
    profiles = ["good", "drifty", "bad-index", "good"]
    args = [a for p in profiles for a in ("--profile", str(UNITS / f"{p}.toml"))]
    # Four units' first norths reach the host at once: its latency, times the time scale,
    # is not the units' (the plan as shipped otherwise).
    code, report, _ = bench_run(*args, plan=at_high_time_scale(PLANS / "quick.toml", tmp_path))
    assert code == 1
    verdicts = [u["verdict"] for u in sorted(report["units"], key=lambda u: u["slot"])]
    assert verdicts[0] == "pass" and verdicts[3] == "pass"
    assert verdicts[1] == "fail" and verdicts[2] == "fail"
    assert len({u["serial"] for u in report["units"]}) == 4
    # Measured at the same time, not one after another: at every orientation the four units'
    # measurement windows overlap. (How much wall time that saves is benchmarks/run_efficiency.)
    windows: dict[tuple, list[tuple[str, str]]] = {}
    for unit in report["units"]:
        for m in unit["measurements"]:
            key = (m["step"], m["orientation_index"], m["repeat"])
            windows.setdefault(key, []).append((m["started"], m["finished"]))
    assert windows and all(len(w) == 4 for w in windows.values())
    for key, w in windows.items():
        assert max(s for s, _ in w) < min(f for _, f in w), key


def test_station_without_tilt_axes_runs_the_level_part_and_says_what_it_skipped(
    bench_run, tmp_path
):
    # Eight level results at latitude 45 cannot prove the spec's 0.1 deg (a good unit's RMS
    # bound is then about 1.7 x 0.06 deg): limits a good unit meets with certainty there.
    acceptance = (PLANS / "acceptance.toml").read_text()
    plan = tmp_path / "level.toml"
    plan.write_text(
        acceptance.replace("azimuth_rms_deg = 0.1", "azimuth_rms_deg = 0.4")
        .replace("azimuth_mean_deg = 0.05", "azimuth_mean_deg = 0.4  #")
        .replace("azimuth_max_abs_deg = 0.3", "azimuth_max_abs_deg = 0.4")
    )
    code, report, _ = bench_run(
        "--station",
        str(STATIONS / "level-only.toml"),
        "--profile",
        str(UNITS / "good.toml"),
        plan=str(plan),
    )
    unit = report["units"][0]
    measured = [m for m in unit["measurements"] if m["step"] == "orientation"]
    assert measured and all(m["table"]["pitch_deg"] == 0 for m in measured)
    skipped = [s["what"] for s in report["skipped"]]
    assert "tilt_alarm" in skipped
    assert sum(s.startswith("orientation") for s in skipped) == 12
    assert code == 0
