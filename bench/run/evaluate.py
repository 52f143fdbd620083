"""Judge one measurement: its truth, the bench's own recomputation and the predicted error.

Every number the verdict rests on is made here from four inputs the bench observed: the
table's read-back angles, the unit's RESULT, its RAW means and the calibration in effect.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench import attitude, model
from bench.angles import difference_deg
from protocol.messages import SENSOR_CHANNELS

ANGLE_KEYS = ("azimuth_deg", "pitch_deg", "roll_deg")


@dataclass(frozen=True)
class Geometry:
    """Where a unit sits: the table's surveyed north offset, the unit's slot offset and the
    table's gimbal chain (its map's axis order and senses)."""

    north_offset_deg: float
    slot_offset_deg: float
    gimbal: attitude.GimbalChain = attitude.ICD_GIMBAL_CHAIN


def angles(azimuth: float, pitch: float, roll: float) -> dict[str, float]:
    return {"azimuth_deg": float(azimuth), "pitch_deg": float(pitch), "roll_deg": float(roll)}


def truth_attitude(table: Mapping[str, float], geometry: Geometry) -> dict[str, float]:
    """The case attitude from the table's read-back angles (the bench's reference)."""
    azimuth, pitch, roll = attitude.case_attitude(
        table["azimuth_deg"],
        table["pitch_deg"],
        table["roll_deg"],
        geometry.north_offset_deg,
        geometry.slot_offset_deg,
        geometry.gimbal,
    )
    return angles(azimuth, pitch, roll)


def raw_means(raw_positions: list[Mapping[str, float]]) -> model.RawMeans:
    p0, p1 = ([position[c] for c in SENSOR_CHANNELS] for position in raw_positions)
    return model.RawMeans.from_positions(p0, p1)


def reference_attitude(
    raw_positions: list[Mapping[str, float]], calibration: Mapping[str, float], latitude_deg: float
) -> dict[str, float]:
    """ICD part C in double precision from the unit's own RAW and calibration."""
    solved = model.solve(
        raw_means(raw_positions), latitude_deg, calibration["eta_deg"], calibration["mu_deg"]
    )
    return angles(solved.azimuth_deg, solved.pitch_deg, solved.roll_deg)


def predicted_error(
    truth: Mapping[str, float],
    latitude_deg: float,
    spec: model.UnitSpec,
    *,
    total_sample_s: float,
) -> dict:
    """The error the unit's nominal spec predicts at this orientation, measured over
    `total_sample_s` (both positions together).

    The plan's spec gives residuals as 1-sigma bounds of independent errors of unknown sign,
    so the prediction is centred on zero and its 1-sigma is the root sum of squares of the
    noise floor and every residual's effect here (eqs. (11), (16), eta/2 and the
    accelerometer term, the x and y residuals each on its own). The terms are reported beside
    it as their shares of that sigma: sigma_deg^2 is noise_sigma_deg^2 plus their squares.
    """
    budget = model.error_budget(
        truth["azimuth_deg"],
        truth["pitch_deg"],
        truth["roll_deg"],
        latitude_deg,
        spec,
        total_sample_s=total_sample_s,
        terms_in_sigma=True,
    )
    return {
        "mean_deg": 0.0,
        "sigma_deg": float(budget.sigma_deg),
        "noise_sigma_deg": float(budget.noise_sigma_deg),
        "drift_deg": float(budget.drift_sigma_deg),
        "index_deg": abs(float(budget.index_deg)),
        "latitude_deg": abs(float(budget.latitude_deg)),
        "accel_deg": float(budget.accel_sigma_deg),
    }


def _difference(measured: float | None, true: float, *, azimuth: bool) -> float | None:
    if measured is None or not math.isfinite(measured):
        return None
    return difference_deg(measured - true) if azimuth else measured - true


def errors(
    measured: Mapping[str, Any], truth: Mapping[str, float], reference: Mapping[str, float] | None
) -> dict[str, float | None]:
    """Measured minus true; the firmware check is measured minus the bench's recomputation."""
    result: dict[str, float | None] = {
        key: _difference(measured[key], truth[key], azimuth=key == "azimuth_deg")
        for key in ANGLE_KEYS
    }
    firmware = None
    if reference is not None:
        gaps = [
            _difference(measured[key], reference[key], azimuth=key == "azimuth_deg")
            for key in ANGLE_KEYS
        ]
        finite = [abs(gap) for gap in gaps if gap is not None]
        firmware = max(finite) if len(finite) == len(gaps) else None
    result["firmware_arithmetic_deg"] = firmware
    return result


def finite_or_none(value: float) -> float | None:
    """JSON has no NaN: a value the unit sent as NaN is stored as null."""
    return float(value) if value is not None and np.isfinite(value) else None
