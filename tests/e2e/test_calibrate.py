"""`northbench calibrate` end to end: the emulated unit's true eta and mu are the truth.

The bad-index profile over-rotates by a known eta with a known mu; the calibration run must
find them within its own uncertainty, that uncertainty must be as small as the geometry
allows (the Cramer-Rao bound, computed here by the independent model of
tests/calibration/calibration_truth.py), and the unit must pass acceptance once they are
written. The calibration run is judged by the calibration's own checks (acceptance checks
would fail the unit by design: it is not calibrated yet, so they are shown skipped), on the
console, in its report, junit.xml, calibration.json and the results database; a unit that
cannot store the result, or whose data do not fit the model, fails them.
"""

from __future__ import annotations

import json
import math
import struct
import tomllib
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import pytest
from e2e_helpers import PLANS, STATIONS, UNITS, run_reports

from bench.db.backend import connect_backend
from tests.calibration.calibration_truth import crlb_deg

pytestmark = pytest.mark.e2e


# The calibration's own checks, in the order the command shows them.
CALIBRATION_CHECKS = [
    "eta_sigma_deg",
    "mu_sigma_deg",
    "residual_chi2",
    "outlier_orientations",
    "write_read_back",
]


def calibration_document(out: Path) -> dict:
    (path,) = out.glob("*/*/calibration.json")
    return json.loads(path.read_text())


def stored_calibration(out: Path) -> tuple[dict, list[dict]]:
    """The calibration row and its check rows, as the results database holds them."""
    backend = connect_backend(out / "results.sqlite", create=False)
    try:
        [row] = backend.query("SELECT * FROM calibrations")
        checks = backend.query(
            "SELECT name, value, limit_value, outcome FROM calibration_checks ORDER BY position"
        )
    finally:
        backend.close()
    return row, checks


def short_plan(tmp_path: Path) -> Path:
    """The calibration plan with 10 s positions: the same geometry, a fifth of the time."""
    plan = tmp_path / "short-calibration.toml"
    text = (PLANS / "calibration.toml").read_text()
    plan.write_text(text.replace("sample_s = 50", "sample_s = 10"))
    return plan


def bad_index_with(tmp_path: Path, name: str, old: str, new: str) -> Path:
    profile = tmp_path / f"{name}.toml"
    text = (UNITS / "bad-index.toml").read_text()
    assert old in text
    profile.write_text(text.replace(old, new))
    return profile


def independent_crlb_deg(document: dict, latitude_deg: float, truth: dict) -> tuple[float, float]:
    """The bounds of (eta, mu) for the attitudes the run measured at (the table's read-back,
    in calibration.json) and the noise it found on each RAW channel."""
    attitudes = [
        (o["azimuth_deg"], o["pitch_deg"], o["roll_deg"]) for o in document["orientations"]
    ]
    sigmas = document["channel_sigmas"]
    return crlb_deg(
        attitudes,
        latitude_deg,
        truth["eta_deg"],
        truth["mu_deg"],
        (sigmas["gx_dph"], sigmas["gy_dph"]),
        (sigmas["ax_g"], sigmas["ay_g"]),
    )


def test_bad_index_unit_is_calibrated_written_and_then_passes(bench_run, tmp_path, capsys):
    truth = tomllib.loads((UNITS / "bad-index.toml").read_text())["sensor"]
    code, after, _ = bench_run(
        "--profile",
        str(UNITS / "bad-index.toml"),
        "--write",
        "--verify",
        "--rerun",
        "off",
        plan="calibration.toml",
        command="calibrate",
    )
    document = calibration_document(tmp_path / "reports")
    assert abs(document["eta_deg"] - truth["eta_deg"]) < 3 * document["eta_sigma_deg"]
    assert abs(document["mu_deg"] - truth["mu_deg"]) < 3 * document["mu_sigma_deg"]
    # Every orientation of the plan was measured: the 8 tilted, then the grid's level headings.
    plan = tomllib.loads((PLANS / "calibration.toml").read_text())
    planned = len(plan["orientations"]) + len(plan["grid"]["headings_deg"])
    assert len(document["orientations"]) == planned
    latitude = tomllib.loads((STATIONS / "emulator.toml").read_text())["latitude_deg"]
    eta_bound, mu_bound = independent_crlb_deg(document, latitude, truth)
    # An unbiased estimate can be no surer than the bound, and should be no less sure.
    assert eta_bound / 1.2 <= document["eta_sigma_deg"] <= 1.2 * eta_bound
    assert mu_bound / 1.2 <= document["mu_sigma_deg"] <= 1.2 * mu_bound
    # mu also carries what no sample shows: the fixture's seating (the station's default
    # 0.002 deg) and the table's read-back (ICD part B's 0.001 deg band, rectangular;
    # float32 rounding), reported beside the statistical sigma and combined with it.
    mu = document["mu_uncertainty"]
    assert mu["statistical_deg"] == document["mu_sigma_deg"]
    assert mu["type_b_deg"] == pytest.approx(math.hypot(0.002, 0.001 / math.sqrt(3)), rel=1e-3)
    assert mu["combined_deg"] == pytest.approx(math.hypot(mu["statistical_deg"], mu["type_b_deg"]))
    assert document["written"]["verified"] is True
    assert document["written"]["eta_deg"] == document["eta_deg"]
    # Before: the uncompensated eta/2 = 0.15 deg fails; after: the acceptance run passes.
    assert document["verify"]["before"]["rms"] > 0.1
    assert document["verify"]["after"]["rms"] < 0.1
    assert after["verdict"] == "pass" and code == 0

    # Judged by its own checks, all passing: the sigmas are at the bounds found above, the
    # crc32 read back is that of the 16 bytes written (ICD A.6).
    checks = {check["name"]: check for check in document["checks"]}
    assert list(checks) == CALIBRATION_CHECKS
    assert {check["outcome"] for check in checks.values()} == {"pass"}
    assert document["verdict"] == "pass"
    assert checks["eta_sigma_deg"]["limit"] == pytest.approx(1.5 * eta_bound, rel=0.2)
    assert checks["residual_chi2"]["value"] == document["residual_chi2"]
    assert checks["outlier_orientations"]["value"] == 0 and document["outliers"] == []
    written = struct.pack("<dd", document["eta_deg"], document["mu_deg"])
    assert checks["write_read_back"]["value"] == zlib.crc32(written)
    # The calibration run's report is judged by the calibration: the acceptance checks of
    # the uncalibrated unit (whose azimuths are off by eta/2 = 0.15 deg) are shown skipped.
    (run,) = [r for r in run_reports(tmp_path / "reports") if r["command"] == "calibrate"]
    assert run["verdict"] == "pass"
    shown = {check["name"]: check for check in run["units"][0]["checks"]}
    assert [shown[name]["outcome"] for name in CALIBRATION_CHECKS] == ["pass"] * 5
    assert shown["azimuth_rms_deg"]["outcome"] == "skipped"
    assert "before its calibration is not judged" in shown["azimuth_rms_deg"]["detail"]
    assert run["units"][0]["statistics"]["azimuth_deg"]["rms"] > 0.1  # measured all the same
    run_dir = next((tmp_path / "reports").glob(f"*/{run['run_id']}"))
    assert "calibration run" in (run_dir / "report.html").read_text(encoding="utf-8")
    # CI reads junit.xml: the calibration's checks are its cases, the accuracy ones skipped.
    junit = ET.parse(run_dir / "junit.xml").getroot()
    cases = {case.get("name"): case for case in junit.iter("testcase")}
    assert (junit.get("failures"), junit.get("errors")) == ("0", "0")
    assert all(cases[name].find("skipped") is None for name in CALIBRATION_CHECKS)
    assert cases["azimuth_rms_deg"].find("skipped") is not None
    console = capsys.readouterr().out.splitlines()
    passed = [line.split()[1] for line in console if line.split()[:1] == ["pass"]]
    assert [name for name in passed if name in CALIBRATION_CHECKS] == CALIBRATION_CHECKS
    assert console[-1].startswith("verdict PASS  (calibration pass, acceptance after it pass)")
    # And the database holds the same checks beside the estimate.
    row, stored = stored_calibration(tmp_path / "reports")
    assert row["verdict"] == "pass" and bool(row["written"])
    assert row["crc32"] == checks["write_read_back"]["value"]
    assert [(c["name"], c["outcome"]) for c in stored] == [
        (name, "pass") for name in CALIBRATION_CHECKS
    ]
    assert stored[0]["value"] == document["eta_sigma_deg"]


def test_a_unit_that_cannot_store_its_calibration_fails_the_read_back(bench_run, tmp_path):
    profile = bad_index_with(
        tmp_path,
        "cal-write-fails",
        "[calibration]",
        "[faults]\ncal_write_fails = true\n\n[calibration]",
    )
    code, _, _ = bench_run(
        "--profile",
        str(profile),
        "--write",
        "--verify",
        "--rerun",
        "off",
        plan=str(short_plan(tmp_path)),
        command="calibrate",
    )
    document = calibration_document(tmp_path / "reports")
    checks = {check["name"]: check for check in document["checks"]}
    assert code == 1 and document["verdict"] == "fail"
    # The estimate is kept; the unit refused to store it (NAK CAL_WRITE_FAILED), so there
    # was nothing to verify: no acceptance run after it.
    truth = tomllib.loads(profile.read_text())["sensor"]
    assert abs(document["eta_deg"] - truth["eta_deg"]) < 3 * document["eta_sigma_deg"]
    assert checks["write_read_back"]["outcome"] == "fail"
    assert "CAL_WRITE_FAILED" in checks["write_read_back"]["detail"]
    assert [c["outcome"] for c in document["checks"][:-1]] == ["pass"] * 4
    assert document["written"] is None and "verify" not in document
    assert len(run_reports(tmp_path / "reports")) == 1
    row, stored = stored_calibration(tmp_path / "reports")
    assert row["verdict"] == "fail" and not row["written"] and row["crc32"] is None
    assert stored[-1]["outcome"] == "fail"


def test_a_drift_change_between_positions_fails_the_chi_square(bench_run, tmp_path):
    # The drift changing between the two positions by 0.2 deg/h (1 sigma) at random is not in
    # the unit's 1 Hz sample spread, which sets the sigmas: each half-sum carries 0.1 deg/h
    # of it against a gyro sigma of ARW 0.001 deg/sqrt(h) over 10 s / sqrt(2) = 0.013 deg/h,
    # so each of the 24 gyro half-sums adds about (0.1 / 0.013)^2 = 56 to the chi-square
    # (1300 +- 400 in all) where the 99.9 % limit for its 62 degrees of freedom is 102.
    profile = bad_index_with(
        tmp_path, "drift-change", "drift_change_sigma_dph = 0.01", "drift_change_sigma_dph = 0.2"
    )
    code, _, _ = bench_run(
        "--profile",
        str(profile),
        "--rerun",
        "off",
        plan=str(short_plan(tmp_path)),
        command="calibrate",
    )
    document = calibration_document(tmp_path / "reports")
    checks = {check["name"]: check for check in document["checks"]}
    assert code == 1 and document["verdict"] == "fail"
    chi2 = checks["residual_chi2"]
    assert chi2["outcome"] == "fail" and chi2["value"] > 3 * chi2["limit"]
    assert checks["write_read_back"]["outcome"] == "skipped"  # no --write


def test_a_level_only_plan_is_refused_for_eta_but_gives_mu_plus_half_eta(bench_run, tmp_path):
    level = tmp_path / "level-calibration.toml"
    level.write_text(
        (PLANS / "quick.toml")
        .read_text()
        .replace('name = "quick"', 'name = "level calibration"')
        .replace("pitch_deg = 5", "pitch_deg = 0")
        .replace("roll_deg = -5", "roll_deg = 0")
    )
    code, _, _ = bench_run(
        "--profile",
        str(UNITS / "bad-index.toml"),
        "--rerun",
        "off",
        plan=str(level),
        command="calibrate",
    )
    document = calibration_document(tmp_path / "reports")
    assert code == 2
    # Eta was not delivered: its check fails, though the exit code blames the plan.
    assert document["checks"][0]["outcome"] == "fail" and document["verdict"] == "fail"
    assert document["eta_deg"] is None and not document["eta_separable"]
    assert "tilt" in document["refused"]
    truth = tomllib.loads((UNITS / "bad-index.toml").read_text())["sensor"]
    alpha = truth["mu_deg"] + truth["eta_deg"] / 2
    assert abs(document["alpha_deg"] - alpha) < 3 * document["alpha_sigma_deg"]
