"""Records shaped as docs/ARCHITECTURE.md ("Records") describes them, with chosen values."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Any

from bench.run.records import MeasurementRecord

FIRST_START = datetime(2024, 5, 1, 10, 0, tzinfo=UTC)


def wrap_deg(angle: float) -> float:
    """Into (-180, 180], as the records' azimuth error is defined."""
    wrapped = (angle + 180.0) % 360.0 - 180.0
    return 180.0 if wrapped == -180.0 else wrapped


def run_info(run_id: str, started: str, **extra: Any) -> dict[str, Any]:
    info = {
        "run_id": run_id,
        "started": started,
        "station": "line-1 station 2",
        "plan": "acceptance",
        "plan_sha256": "ab" * 32,
        "bench_version": "0.1.0",
        "git_commit": "0123456789abcdef0123456789abcdef01234567",
        "report_path": f"reports/{run_id}/report.json",
    }
    return info | extra


def unit(serial: str, slot: int = 0, **extra: Any) -> dict[str, Any]:
    return {
        "slot": slot,
        "serial": serial,
        "verdict": None,
        "time_to_first_north_s": 118.25,
        "firmware": "NF-2.3.1",
        "self_test": {"passed": True, "faults": []},
    } | extra


def measurement(
    index: int, serial: str, truth_azimuth: float, measured_azimuth: float
) -> MeasurementRecord:
    """A full measurement record; the error is the test's own wrapped difference."""
    return MeasurementRecord(**measurement_json(index, serial, truth_azimuth, measured_azimuth))


def measurement_json(
    index: int, serial: str, truth_azimuth: float, measured_azimuth: float
) -> dict[str, Any]:
    """The record's report.json form (what the database keeps as `record_json`)."""
    started = FIRST_START + timedelta(minutes=index)
    return {
        "index": index,
        "step": "orientation",
        "orientation_index": index,
        "orientation": {"azimuth_deg": 45.0 * index, "pitch_deg": 10.0, "roll_deg": -5.0},
        "repeat": 0,
        "slot": 0,
        "serial": serial,
        "started": started.isoformat(),
        "finished": (started + timedelta(seconds=56.5)).isoformat(),
        "result_id": 1000 + index,
        "table": {"azimuth_deg": 45.0 * index, "pitch_deg": 10.0, "roll_deg": -5.0},
        "truth": {"azimuth_deg": truth_azimuth, "pitch_deg": 9.75, "roll_deg": -5.125},
        "measured": {
            "azimuth_deg": measured_azimuth,
            "pitch_deg": 9.7501,
            "roll_deg": -5.1249,
            "latitude_deg": 39.9,
            "duration_ms": 106000,
            "flags": ["LATITUDE_REMOTE"],
            "sigma_deg": 0.03,
        },
        "reference": {"azimuth_deg": measured_azimuth + 1e-6, "pitch_deg": 9.7501},
        "error": {
            "azimuth_deg": wrap_deg(measured_azimuth - truth_azimuth),
            "pitch_deg": 0.0001,
            "roll_deg": 0.0001,
            "firmware_arithmetic_deg": -1e-6,
        },
        "predicted": {"mean_deg": 0.002, "sigma_deg": 0.031, "noise_deg": 0.029},
        "raw": {"positions": [{"gx_dph": 11.5}, {"gx_dph": -11.4}]},
        "calibration": {"eta_deg": 0.01, "mu_deg": -0.02, "crc32": 0xDEADBEEF},
    }


def checks(rms: float) -> list[dict[str, Any]]:
    return [
        {
            "name": "azimuth_rms",
            "value": rms,
            "limit": 0.1,
            "comparison": "<=",
            "unit": "deg",
            "outcome": "pass" if rms <= 0.1 else "fail",
            "detail": "8 orientations",
        },
        {
            "name": "self_test",
            "value": True,
            "limit": None,
            "comparison": "==",
            "unit": None,
            "outcome": "pass",
            "detail": None,
        },
    ]
