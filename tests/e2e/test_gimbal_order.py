"""A table whose azimuth axis is the inner gimbal (outer pitch, middle roll, inner azimuth),
run end to end: the emulated table's physics and the bench's truth both follow its map."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from e2e_helpers import ROOT, STATIONS, UNITS
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.e2e

GIMBAL_KEYS = {"pitch": "outer", "roll": "middle", "azimuth": "inner"}
# Four level headings, then tilts at headings where the inner azimuth axis moves the tilt
# between the case's pitch and roll.
PLAN = """schema = "northbench.plan/1"
name = "inner-azimuth"
sample_s = 50  # the unit's default: its 0.035 deg 1-sigma, with margin under the RMS bound
steps = ["power_on", "self_test", "orientations"]
orientations = [
    { azimuth_deg = 0 },
    { azimuth_deg = 90 },
    { azimuth_deg = 180 },
    { azimuth_deg = 270 },
    { azimuth_deg = 30, pitch_deg = 10 },
    { azimuth_deg = 120, roll_deg = 10 },
    { azimuth_deg = 210, pitch_deg = -5, roll_deg = 5 },
    { azimuth_deg = 300, pitch_deg = 10 },
]
"""


def inner_azimuth_station(tmp_path: Path) -> Path:
    text = (ROOT / "fixtures" / "tables" / "default.toml").read_text()
    for axis, place in GIMBAL_KEYS.items():
        # The default map states every axis's place; this table's replaces it.
        pattern = rf'(\[axes\.{axis}\][^\[]*?\ngimbal = )"\w+"'
        text, count = re.subn(pattern, rf'\1"{place}"', text, count=1)
        assert count == 1
    (tmp_path / "tables").mkdir()
    (tmp_path / "tables" / "inner-azimuth.toml").write_text(text)
    (tmp_path / "stations").mkdir()
    station = tmp_path / "stations" / "inner-azimuth.toml"
    station.write_text(
        (STATIONS / "emulator.toml")
        .read_text()
        .replace("../tables/default.toml", "../tables/inner-azimuth.toml")
    )
    return station


def scipy_inner_azimuth_case(table: dict, north_offset_deg: float) -> tuple[float, float, float]:
    """Body to NED by intrinsic turns: the base (north offset about down), then the outer
    pitch, the middle roll, the inner azimuth; the case's 3-2-1 angles (slot offset 0)."""
    case = (
        Rotation.from_euler("Z", north_offset_deg, degrees=True)
        * Rotation.from_euler("Y", table["pitch_deg"], degrees=True)
        * Rotation.from_euler("X", table["roll_deg"], degrees=True)
        * Rotation.from_euler("Z", table["azimuth_deg"], degrees=True)
    )
    yaw, pitch, roll = case.as_euler("ZYX", degrees=True)
    return float(np.mod(yaw, 360.0)), float(pitch), float(roll)


def wrapped(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def test_an_inner_azimuth_table_gets_its_own_truth_and_a_good_unit_passes(bench_run, tmp_path):
    (tmp_path / "plan.toml").write_text(PLAN)
    station = inner_azimuth_station(tmp_path)
    code, report, _ = bench_run(
        "--station",
        str(station),
        "--profile",
        str(UNITS / "good.toml"),
        "--rerun",
        "off",
        plan=str(tmp_path / "plan.toml"),
    )
    assert code == 0 and report["verdict"] == "pass"
    table = report["station"]["table"]
    assert table["gimbal"] == [{"axis": a, "sense": 1} for a in ("pitch", "roll", "azimuth")]
    north = table["north_offset_deg"]
    assert report["station"]["units"][0]["slot_offset_deg"] == 0.0  # the case is the platform
    limits = report["plan"]["limits"]
    records = [m for m in report["units"][0]["measurements"] if m["step"] == "orientation"]
    assert len(records) == 8
    default_errors, is_level = [], []
    for m in records:
        # The bench's truth is the inner-azimuth composition of the table's read-back.
        expected = scipy_inner_azimuth_case(m["table"], north)
        assert abs(wrapped(m["truth"]["azimuth_deg"] - expected[0])) < 1e-6
        assert m["truth"]["pitch_deg"] == pytest.approx(expected[1], abs=1e-6)
        assert m["truth"]["roll_deg"] == pytest.approx(expected[2], abs=1e-6)
        # ICD part B's order would take the read-back as the case's 3-2-1 angles directly.
        measured, t = m["measured"], m["table"]
        is_level.append(m["orientation"]["pitch_deg"] == m["orientation"]["roll_deg"] == 0.0)
        default_errors.append(
            (
                wrapped(measured["azimuth_deg"] - t["azimuth_deg"] - north),
                measured["pitch_deg"] - t["pitch_deg"],
                measured["roll_deg"] - t["roll_deg"],
            )
        )
    errors, is_level = np.array(default_errors), np.array(is_level)
    level, tilted = errors[is_level], errors[~is_level]
    assert len(level) == len(tilted) == 4
    # At level the orders agree; tilted, the wrong order misjudges the good unit by far more
    # than every limit: the azimuth by a second-order 0.1 to 0.4 deg (RMS and max checks
    # fail), pitch and roll by degrees, against limits of 0.05 deg.
    assert np.abs(level[:, 1:]).max() < limits["pitch_max_abs_deg"]
    assert math.sqrt(np.mean(errors[:, 0] ** 2)) > limits["azimuth_rms_deg"]
    assert np.abs(tilted[:, 0]).max() > limits["azimuth_max_abs_deg"]
    assert np.abs(tilted[:, 1]).max() > 20 * limits["pitch_max_abs_deg"]
    assert np.abs(tilted[:, 2]).max() > 20 * limits["roll_max_abs_deg"]
