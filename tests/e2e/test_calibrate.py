"""`northbench calibrate` end to end: the emulated unit's true eta and mu are the truth.

The bad-index profile over-rotates by a known eta with a known mu; the calibration run must
find them within its own uncertainty, that uncertainty must be as small as the geometry
allows (the Cramer-Rao bound), and the unit must pass acceptance once they are written.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from e2e_helpers import PLANS, UNITS

pytestmark = pytest.mark.e2e


def calibration_document(out: Path) -> dict:
    (path,) = out.glob("*/*/calibration.json")
    return json.loads(path.read_text())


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
    assert document["eta_sigma_deg"] <= 1.2 * document["eta_crlb_deg"]
    assert abs(document["mu_deg"] - truth["mu_deg"]) < 3 * document["mu_sigma_deg"]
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
