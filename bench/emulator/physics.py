"""What an emulated unit's sensors produce and what its DSP computes from them.

Sensors: each 1 Hz sample is the reference model's noise-free reading (`bench.model`) at the
case attitude of that sample's instant, plus white noise, plus the profile's slow noise (bias
instability and rate random walk, `bench.sensor_noise`: one process through both windows of
a measurement, in the sensor frame like the drift it perturbs); a table that moves during a
window therefore shows in the samples as it would on a real cluster. The gyro sees the earth rate at
each instant's attitude; the table's own turning rate is not added, because the result of a
window with motion is flagged MOTION and carries no azimuth anyway.

DSP: ICD part C in float32 with the stored calibration, the tilt limit and the unit's own
1-sigma estimate. Every random number comes from the generator the caller passes, one per
result, so the physics of a result never depends on when bytes happened to arrive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bench import model, sensor_noise
from bench.emulator.profile import UnitProfile
from protocol.messages import ResultFlags

TILT_LIMIT_DEG = 15.0  # A.5; exactly 15 is still valid (A.6)
# The unit judges tilt at the resolution it reports angles with, so that a case held at
# exactly 15 degrees is not failed by float32 rounding or by a microradian of noise.
TILT_RESOLUTION_DEG = 0.01


def samples_per_position(sample_ms: int) -> int:
    """A.6: each position holds floor(sample_ms / 1000) one-hertz samples."""
    return sample_ms // 1000


def sample_instants(window_start_s: float, count: int) -> NDArray[np.float64]:
    """Instrument time of each 1 Hz sample: the middle of its one-second interval."""
    return window_start_s + np.arange(count, dtype=np.float64) + 0.5


def draw_drift_change(profile: UnitProfile, rng: np.random.Generator) -> tuple[float, float]:
    """The random part of the drift change between the positions for one measurement."""
    x, y = rng.standard_normal(2) * profile.sensor.drift_change_sigma_dph
    return float(x), float(y)


def slow_noise(profile: UnitProfile, rng: np.random.Generator) -> sensor_noise.SlowNoise:
    """One measurement's slow noise of the four channels (gx, gy, ax, ay), from its own rng."""
    s = profile.sensor
    gyro_walk = sensor_noise.rrw_per_sqrt_s(s.rrw_dphph)
    return sensor_noise.SlowNoise(
        (s.bias_instability_dph, s.bias_instability_dph, *(2 * (s.accel_bias_instability_g,))),
        (gyro_walk, gyro_walk, 0.0, 0.0),
        rng,
    )


@dataclass(frozen=True)
class PositionData:
    """One index position: samples (n x 4: gx_dph, gy_dph, ax_g, ay_g) and the temperature."""

    samples: NDArray[np.float64]
    temperature_c: float

    @property
    def count(self) -> int:
        return int(self.samples.shape[0])

    def means(self) -> tuple[float, float, float, float]:
        """The RAW means (A.4): the average of the 1 Hz samples."""
        gx, gy, ax, ay = self.samples.mean(axis=0)
        return float(gx), float(gy), float(ax), float(ay)


def simulate_position(
    position: int,
    case_euler: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    latitude_deg: float,
    params: model.UnitParams,
    temperature_c: float,
    rng: np.random.Generator,
    slow: NDArray[np.float64] | None = None,
) -> PositionData:
    """The samples of index `position` (0 or 1), one per case attitude given; `slow` is the
    slow noise at their instants (n x 4, `SlowNoise.at`), if any."""
    azimuth, pitch, roll = case_euler
    raw = model.sensor_means(azimuth, pitch, roll, latitude_deg, params)
    clean = np.stack(raw.positions()[position], axis=-1).reshape(-1, 4)
    gyro = float(model.gyro_sample_sigma_dph(params))
    accel = float(model.accel_sample_sigma_g(params))
    noise = rng.standard_normal(clean.shape) * np.array([gyro, gyro, accel, accel])
    if slow is not None:
        noise += slow
    return PositionData(clean + noise, temperature_c)


@dataclass(frozen=True)
class Answer:
    """The RESULT fields the DSP computes (azimuth NaN unless VALID)."""

    azimuth_deg: float
    pitch_deg: float
    roll_deg: float
    flags: ResultFlags
    sigma_deg: float


def calibration_flag(cal_eta_deg: float, cal_mu_deg: float) -> ResultFlags:
    """RESULT's CAL_APPLIED: the stored eta or mu is non-zero."""
    return ResultFlags.CAL_APPLIED if (cal_eta_deg, cal_mu_deg) != (0.0, 0.0) else ResultFlags(0)


def compute_answer(
    positions: tuple[PositionData, PositionData],
    latitude_deg: float,
    cal_eta_deg: float,
    cal_mu_deg: float,
    motion: bool,
    profile: UnitProfile,
) -> Answer:
    """ICD part C in float32 with the stored calibration, then the validity flags."""
    raw = model.RawMeans.from_positions(positions[0].means(), positions[1].means())
    solved = model.solve(raw, latitude_deg, cal_eta_deg, cal_mu_deg, dtype=np.float32)
    azimuth, pitch, roll = (
        float(solved.azimuth_deg),
        float(solved.pitch_deg),
        float(solved.roll_deg),
    )
    flags = calibration_flag(cal_eta_deg, cal_mu_deg)
    if motion:
        flags |= ResultFlags.MOTION
    if max(abs(pitch), abs(roll)) - TILT_LIMIT_DEG > TILT_RESOLUTION_DEG / 2:
        flags |= ResultFlags.TILT_EXCEEDED
    if flags & (ResultFlags.MOTION | ResultFlags.TILT_EXCEEDED) or not math.isfinite(azimuth):
        return Answer(math.nan, pitch, roll, flags, math.nan)
    return Answer(
        azimuth,
        pitch,
        roll,
        flags | ResultFlags.VALID,
        own_sigma_deg(solved, latitude_deg, positions, profile),
    )


def own_sigma_deg(
    solved: model.Attitude,
    latitude_deg: float,
    positions: tuple[PositionData, PositionData],
    profile: UnitProfile,
) -> float:
    """The unit's 1-sigma: its specified noise carried through the sensitivities at the
    attitude it measured (the noise floor at level)."""
    budget = model.error_budget(
        float(solved.azimuth_deg),
        float(solved.pitch_deg),
        float(solved.roll_deg),
        latitude_deg,
        model.UnitSpec(arw_dpsh=profile.sensor.arw_dpsh),
        total_sample_s=float(positions[0].count + positions[1].count),
        accel_noise_g=profile.sensor.accel_noise_g,
    )
    return float(budget.noise_sigma_deg)
