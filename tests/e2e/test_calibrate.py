"""`northbench calibrate` end to end: the emulated unit's true eta and mu are the truth.

The bad-index profile over-rotates by a known eta with a known mu; the calibration run must
find them within its own uncertainty, that uncertainty must be as small as the geometry
allows (the Cramer-Rao bound, computed here by the independent model of
tests/calibration/calibration_truth.py), and the unit must pass acceptance once they are
written.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from e2e_helpers import PLANS, STATIONS, UNITS

from tests.calibration.calibration_truth import crlb_deg

pytestmark = pytest.mark.e2e


def calibration_document(out: Path) -> dict:
    (path,) = out.glob("*/*/calibration.json")
    return json.loads(path.read_text())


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


def test_bad_index_unit_is_calibrated_written_and_then_passes(bench_run, tmp_path):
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
    assert document["written"]["verified"] is True
    assert document["written"]["eta_deg"] == document["eta_deg"]
    # Before: the uncompensated eta/2 = 0.15 deg fails; after: the acceptance run passes.
    assert document["verify"]["before"]["rms"] > 0.1
    assert document["verify"]["after"]["rms"] < 0.1
    assert after["verdict"] == "pass" and code == 0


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
    assert document["eta_deg"] is None and not document["eta_separable"]
    assert "tilt" in document["refused"]
    truth = tomllib.loads((UNITS / "bad-index.toml").read_text())["sensor"]
    alpha = truth["mu_deg"] + truth["eta_deg"] / 2
    assert abs(document["alpha_deg"] - alpha) < 3 * document["alpha_sigma_deg"]
