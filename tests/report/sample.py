"""A realistic run report built from a simple model that shares no code with the bench.

Two units on a three-axis table, eight headings at three tilts plus one tilt-alarm step. The
truth is composed with scipy rotations, the raw means come from a forward model (earth rate
and gravity seen by the sensor cluster at both index positions, plus bias and noise), and the
azimuth errors are drawn from the paper's drift sensitivity (ICD part C) at each attitude.
The second unit is hostile: its serial, firmware and NAK texts are what a broken or malicious
device could send. `SampleRun.calls` are the observer hooks a run would make, in order, so a
test can replay them into any `RunObserver`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from bench.run.records import measurement_from_json, unit_from_json

HOSTILE_SERIAL = "<script>alert(1)</script>/../x"
HOSTILE_FIRMWARE = "fw \"1.2' <b>\x07\x1b[31m\x00"
HOSTILE_NAK = 'NAK PARAM_RANGE detail "<img src=http://evil.example/x.png>" \u202eevil'
RUN_ID = "20240501T080000Z-3fa2c1"
STARTED = datetime(2024, 5, 1, 8, 0, 0, tzinfo=UTC)

EARTH_RATE_DPH = 15.0410668761
LATITUDE_DEG = 31.2
TIME_SCALE = 50.0
NORTH_OFFSET_DEG = 12.5
SAMPLE_MS = 20_000
INDEXING_MS = 6_000
DRIFT_SIGMA_DPH = 0.01  # residual random drift after the half-difference
INDEX_RESIDUAL_DEG = 0.004  # uncompensated index error: biases azimuth by half of it
CONFIDENCE = 0.95

HEADINGS = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0]
TILTS = [(0.0, 0.0), (10.0, 0.0), (0.0, -10.0)]
TILT_ALARM = (20.0, 0.0)


@dataclass
class UnitModel:
    slot: int
    serial: str
    firmware: str
    slot_offset_deg: float
    eta_deg: float
    mu_deg: float
    gyro_bias_dph: tuple[float, float]
    accel_bias_g: tuple[float, float]
    boot_ids: list[int]
    outlier_index: int | None = None


@dataclass
class SampleRun:
    """The report, the 1 Hz samples behind its raw means, and the hook calls that made it."""

    report: dict[str, Any]
    samples: dict[tuple[int, int, int], list[dict[str, float]]] = field(default_factory=dict)
    calls: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)

    def drive(self, observer: Any) -> None:
        for name, args in self.calls:
            getattr(observer, name)(*args)


UNITS = [
    UnitModel(
        0, "NF-2024-0042", "2.3.1", 0.0, 0.05, -0.2, (0.31, -0.22), (1e-4, -2e-4), [0x1A2B3C4D]
    ),
    UnitModel(
        1,
        HOSTILE_SERIAL,
        HOSTILE_FIRMWARE,
        90.0,
        -0.03,
        0.4,
        (-0.12, 0.08),
        (-3e-4, 1e-4),
        [0x1234ABCD, 0x55AA0001],
        outlier_index=5,
    ),
]


def _iso(t_wall_s: float) -> str:
    return (STARTED + timedelta(seconds=t_wall_s)).isoformat().replace("+00:00", "Z")


def _wrap180(angle: float) -> float:
    """Into (-180, 180]."""
    wrapped = math.fmod(angle, 360.0)
    if wrapped > 180.0:
        wrapped -= 360.0
    elif wrapped <= -180.0:
        wrapped += 360.0
    return wrapped


def case_rotation(table: tuple[float, float, float], slot_offset_deg: float) -> Rotation:
    """Case to NED: the table's 3-2-1 angles (azimuth from true north), then the slot's turn."""
    azimuth, pitch, roll = table
    platform = Rotation.from_euler("ZYX", [azimuth + NORTH_OFFSET_DEG, pitch, roll], degrees=True)
    return platform * Rotation.from_euler("Z", slot_offset_deg, degrees=True)


def predicted_sigma_deg(azimuth: float, pitch: float, roll: float) -> float:
    """1-sigma azimuth error from random drift on both sensing axes (ICD part C sensitivity)."""
    psi, theta, gamma = (math.radians(a) for a in (azimuth, pitch, roll))
    phi = math.radians(LATITUDE_DEG)
    a = (math.tan(theta) * math.tan(gamma) * math.cos(psi) - math.sin(psi) / math.cos(theta)) / (
        math.cos(phi)
    )
    b = math.cos(psi) / (math.cos(gamma) * math.cos(phi))
    return math.degrees(math.hypot(a, b) * DRIFT_SIGMA_DPH / EARTH_RATE_DPH)


def _raw(
    unit: UnitModel, case: Rotation, rng: np.random.Generator
) -> tuple[list[dict[str, Any]], list[list[dict[str, float]]]]:
    """Both positions' means and their 1 Hz samples, from earth rate and gravity in the sensor."""
    phi = math.radians(LATITUDE_DEG)
    earth_ned = EARTH_RATE_DPH * np.array([math.cos(phi), 0.0, -math.sin(phi)])
    up_ned = np.array([0.0, 0.0, -1.0])  # specific force at rest points up
    count = SAMPLE_MS // 1000
    means, per_position = [], []
    for position in (0, 1):
        index_angle = unit.mu_deg + position * (180.0 + unit.eta_deg)
        to_sensor = Rotation.from_euler("Z", index_angle, degrees=True).inv() * case.inv()
        rate, force = to_sensor.apply(earth_ned), to_sensor.apply(up_ned)
        samples = [
            {
                "gx_dph": float(rate[0] + unit.gyro_bias_dph[0] + rng.normal(0, 0.05)),
                "gy_dph": float(rate[1] + unit.gyro_bias_dph[1] + rng.normal(0, 0.05)),
                "ax_g": float(force[0] + unit.accel_bias_g[0] + rng.normal(0, 2e-5)),
                "ay_g": float(force[1] + unit.accel_bias_g[1] + rng.normal(0, 2e-5)),
            }
            for _ in range(count)
        ]
        mean = {key: float(np.mean([s[key] for s in samples])) for key in samples[0]}
        means.append(mean | {"samples": count, "temperature_c": float(24.0 + rng.normal(0, 0.3))})
        per_position.append(samples)
    return means, per_position


def _statistics(errors: list[float]) -> dict[str, Any]:
    values = np.asarray(errors)
    n = len(values)
    rms = float(np.sqrt(np.mean(values**2)))
    return {
        "n": n,
        "mean": float(values.mean()),
        "std": float(values.std(ddof=1)),
        "rms": rms,
        "max_abs": float(np.abs(values).max()),
        "rms_upper_bound": math.sqrt(n * rms * rms / chi2.ppf(1 - CONFIDENCE, n)),
        "confidence": CONFIDENCE,
    }


def _check(name: str, value: Any, limit: Any, comparison: str, unit: str, outcome: str, detail=""):
    return {
        "name": name,
        "value": value,
        "limit": limit,
        "comparison": comparison,
        "unit": unit,
        "outcome": outcome,
        "detail": detail,
    }


def _checks(unit: UnitModel, stats: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Hand-judged checks: the clean unit passes; the hostile one shows every other outcome."""
    az = stats["azimuth_deg"]
    if unit.outlier_index is None:
        rms_limit = 2.0 * az["rms_upper_bound"]
        return [
            _check("azimuth_rms", az["rms"], rms_limit, "<=", "deg", "pass"),
            _check("azimuth_mean", az["mean"], 0.05, "abs<=", "deg", "pass"),
            _check("pitch_rms", stats["pitch_deg"]["rms"], 0.05, "<=", "deg", "pass"),
            _check("time_to_first_north", 171.5, 180.0, "<=", "s", "pass"),
            _check("tilt_alarm", "TILT_EXCEEDED", "TILT_EXCEEDED", "==", "", "pass"),
        ]
    # Between the estimate and its upper bound: met on this sample, not with confidence.
    rms_limit = (az["rms"] + az["rms_upper_bound"]) / 2.0
    bound = f"{az['rms_upper_bound']:.4g} deg upper bound exceeds the limit"
    return [
        _check("azimuth_rms", az["rms"], rms_limit, "<=", "deg", "marginal", bound),
        _check("azimuth_max_abs", az["max_abs"], 0.3, "abs<=", "deg", "fail"),
        _check("motion_flag", None, None, "", "", "skipped", "table has no rate mode"),
        _check("self_test", None, None, "", "", "error", f"no SELF_TEST_REPORT from {unit.serial}"),
        _check("tilt_alarm", "TILT_EXCEEDED", "TILT_EXCEEDED", "==", "", "pass"),
    ]


def _verdict(outcomes: list[str]) -> str:
    severity = {"pass": 0, "skipped": 0, "marginal": 1, "fail": 2, "error": 3}
    worst = max(outcomes, key=severity.__getitem__)
    return "pass" if worst == "skipped" else worst


def build_sample(seed: int = 7) -> SampleRun:
    rng = np.random.default_rng(seed)
    plan_text = b"[plan]\nname = 'acceptance'\n"
    station_units = [{"slot": u.slot, "port": f"/dev/ttyUSB{u.slot}"} for u in UNITS]
    report: dict[str, Any] = {
        "schema": "northbench.report/1",
        "run_id": RUN_ID,
        "command": "run",
        "verdict": "incomplete",
        "complete": False,
        "started": _iso(0.0),
        "finished": None,
        "wall_s": 0.0,
        "error": None,
        "bench": {"version": "0.1.0", "git_commit": "0123456789abcdef0123456789abcdef01234567"},
        "station": {
            "name": "line 2 bench A",
            "path": "stations/line2.toml",
            "latitude_deg": LATITUDE_DEG,
            "time_scale": TIME_SCALE,
            "table": {
                "url": "tcp://127.0.0.1:5020",
                "device_id": 1,
                "map": None,
                "north_offset_deg": NORTH_OFFSET_DEG,
                "axes": ["azimuth", "pitch", "roll"],
            },
            "units": station_units,
        },
        "plan": {
            "name": "acceptance",
            "path": "plans/acceptance.toml",
            "sha256": hashlib.sha256(plan_text).hexdigest(),
            "limits": {"azimuth_rms_deg": 0.1, "azimuth_max_abs_deg": 0.3, "pitch_rms_deg": 0.05},
            "steps": ["orientation", "tilt_alarm"],
        },
        "emulator": {"seed": seed, "profiles": ["nominal", "hostile"]},
        "operator": None,
        "scanned_serials": None,
        "skipped": [{"what": "motion step", "reason": "table has no rate mode on this station"}],
        "prompts": [],
        "units": [],
        "timeline": [],
    }
    run = SampleRun(report)
    header = {k: v for k, v in report.items() if k not in ("units", "timeline")}
    run.calls.append(("run_started", (header,)))

    def timeline(t: float, slot: int | None, what: str) -> None:
        report["timeline"].append({"t_wall_s": t, "slot": slot, "what": what})

    timeline(0.0, None, "run started")
    units: dict[int, dict[str, Any]] = {}
    for unit in UNITS:
        t = 0.05 + 0.01 * unit.slot
        run.calls.append(("unit_identified", (t, unit.slot, unit.serial, unit.firmware)))
        run.calls.append(("unit_state", (t, unit.slot, "READY", 100)))
        timeline(t, unit.slot, f"identified {unit.serial} firmware {unit.firmware}")
        units[unit.slot] = {
            "slot": unit.slot,
            "port": f"/dev/ttyUSB{unit.slot}",
            "serial": unit.serial,
            "firmware": unit.firmware,
            "capabilities": ["AUTO_MEASURE", "GET_SAMPLES"],
            "boot_ids": unit.boot_ids,
            "verdict": "incomplete",
            "time_to_first_north_s": 171.5,
            "first_north": None,
            "latitude_range": "PARAM_RANGE",
            "measuring": True,
            "self_test": {"passed": unit.outlier_index is None, "faults": []},
            "calibration": {"eta_deg": unit.eta_deg, "mu_deg": unit.mu_deg, "crc32": 0x9A3C21F0},
            "measurements": [],
            "statistics": {},
            "decision": None,
            "checks": [],
            "events": [],
            "link": {},
        }

    orientations = [("orientation", (h, p, r)) for p, r in TILTS for h in HEADINGS]
    orientations.append(("tilt_alarm", (0.0, *TILT_ALARM)))
    cycle_s = (2 * SAMPLE_MS + INDEXING_MS) / 1000.0 / TIME_SCALE + 0.3
    for index, (step, commanded) in enumerate(orientations):
        t_move = 0.2 + index * cycle_s
        table = [a + float(rng.normal(0, 1e-4)) for a in commanded]
        table_angles = dict(zip(("azimuth_deg", "pitch_deg", "roll_deg"), table, strict=True))
        run.calls.append(("table_moved", (t_move, table_angles)))
        timeline(t_move, None, "table at " + " / ".join(f"{a:.1f}" for a in commanded))
        for unit in UNITS:
            t_done = t_move + cycle_s - 0.05 + 0.01 * unit.slot
            record = _measurement(unit, index, step, commanded, table, t_move, t_done, rng, run)
            for state, progress in (("SAMPLING_A", 0), ("INDEXING", 45), ("SAMPLING_B", 55)):
                run.calls.append(("unit_state", (t_move + 0.1, unit.slot, state, progress)))
            run.calls.append(("unit_state", (t_done, unit.slot, "READY", 100)))
            run.calls.append(("measurement", (t_done, unit.slot, measurement_from_json(record))))
            units[unit.slot]["measurements"].append(record)
            timeline(t_done, unit.slot, f"measurement {index} done")
        if index == 3:
            t_nak = t_move + 0.12
            run.calls.append(("protocol_event", (t_nak, 1, "warn", HOSTILE_NAK)))
            units[1]["events"].append({"t_wall_s": t_nak, "kind": "nak", "detail": HOSTILE_NAK})
            reboot = "boot id changed 0x1234abcd -> 0x55aa0001: unit restarted"
            run.calls.append(("protocol_event", (t_nak + 0.01, 1, "error", reboot)))
            event = {"t_wall_s": t_nak + 0.01, "kind": "reboot", "detail": reboot}
            units[1]["events"].append(event)

    t_end = 0.2 + len(orientations) * cycle_s
    for unit in UNITS:
        entry = units[unit.slot]
        valid = [m for m in entry["measurements"] if m["error"]["azimuth_deg"] is not None]
        entry["statistics"] = {
            axis: _statistics([m["error"][axis] for m in valid])
            for axis in ("azimuth_deg", "pitch_deg", "roll_deg")
        }
        entry["checks"] = _checks(unit, entry["statistics"])
        entry["verdict"] = _verdict([c["outcome"] for c in entry["checks"]])
        hostile = unit.outlier_index is not None
        entry["link"] = {
            "frames_rx": 812 + 40 * unit.slot,
            "frames_tx": 640,
            "retransmissions": 3 if hostile else 0,
            "timeouts": 1 if hostile else 0,
            "discarded_bytes": 17 if hostile else 0,
            "header_crc_errors": 1 if hostile else 0,
            "payload_crc_errors": 0,
            "naks": 1 if hostile else 0,
        }
        run.calls.append(("unit_finished", (unit.slot, unit_from_json(entry))))
        timeline(t_end, unit.slot, f"verdict {entry['verdict']}")
        report["units"].append(entry)

    severity = {"pass": 0, "marginal": 1, "fail": 2, "error": 3}
    report["verdict"] = max((u["verdict"] for u in report["units"]), key=severity.__getitem__)
    report["complete"] = True
    report["finished"] = _iso(t_end)
    report["wall_s"] = t_end
    timeline(t_end, None, "run finished")
    run.calls.append(("run_finished", (report,)))
    return run


def _measurement(
    unit: UnitModel,
    index: int,
    step: str,
    commanded: tuple[float, float, float],
    table: list[float],
    t_move: float,
    t_done: float,
    rng: np.random.Generator,
    run: SampleRun,
) -> dict[str, Any]:
    case = case_rotation(tuple(table), unit.slot_offset_deg)
    truth_az, truth_pitch, truth_roll = case.as_euler("ZYX", degrees=True)
    truth_az %= 360.0
    result_id = 100 + 400 * unit.slot + index
    raw, samples = _raw(unit, case, rng)
    for position, position_samples in enumerate(samples):
        run.samples[(unit.slot, result_id, position)] = position_samples
        run.calls.append(("samples", (unit.slot, result_id, position, position_samples)))
    pitch = truth_pitch + float(rng.normal(0, 0.003))
    roll = truth_roll + float(rng.normal(0, 0.003))
    if step == "tilt_alarm":
        measured_az, sigma, flags, mean = None, None, ["TILT_EXCEEDED", "CAL_APPLIED"], None
        error_az = reference = None
    else:
        sigma = predicted_sigma_deg(truth_az, truth_pitch, truth_roll)
        mean = INDEX_RESIDUAL_DEG / 2 * math.cos(math.radians(truth_roll))
        mean /= math.cos(math.radians(truth_pitch))
        drawn = 0.4 if index == unit.outlier_index else float(rng.normal(mean, sigma))
        measured_az = (truth_az + drawn) % 360.0
        error_az = _wrap180(measured_az - truth_az)
        flags = ["VALID", "CAL_APPLIED"]
        reference = {"azimuth_deg": measured_az, "pitch_deg": pitch, "roll_deg": roll}
    angles = ("azimuth_deg", "pitch_deg", "roll_deg")
    return {
        "index": index,
        "step": step,
        "orientation_index": index,
        "orientation": dict(zip(angles, commanded, strict=True)),
        "repeat": 0,
        "slot": unit.slot,
        "serial": unit.serial,
        "started": _iso(t_move + 0.05),
        "finished": _iso(t_done),
        "result_id": result_id,
        "table": dict(zip(angles, table, strict=True)),
        "truth": {"azimuth_deg": truth_az, "pitch_deg": truth_pitch, "roll_deg": truth_roll},
        "measured": {
            "azimuth_deg": measured_az,
            "pitch_deg": pitch,
            "roll_deg": roll,
            "latitude_deg": LATITUDE_DEG,
            "duration_ms": 2 * SAMPLE_MS + INDEXING_MS,
            "flags": flags,
            "sigma_deg": sigma,
        },
        "reference": reference,
        "error": {
            "azimuth_deg": error_az,
            "pitch_deg": pitch - truth_pitch,
            "roll_deg": roll - truth_roll,
            "firmware_arithmetic_deg": 0.0 if reference else None,
        },
        "predicted": {
            "mean_deg": mean,
            "sigma_deg": sigma,
            "drift_deg": sigma,
            "index_error_deg": mean,
        },
        "raw": raw,
        "calibration": {"eta_deg": unit.eta_deg, "mu_deg": unit.mu_deg, "crc32": 0x9A3C21F0},
        "attempts": 1,
    }
