"""Azimuth errors of simulated units over a plan's orientations, for the Monte Carlo of the
operating characteristic.

Two models:
- `independent_errors`: n independent zero-mean normal errors of the given RMS, the case the
  chi-square and SPRT formulas assume;
- `HeadingDependentModel`: the emulator's error model (`bench.model`'s sensitivities at each
  orientation): per unit, residual drifts, an index residual, a latitude error and
  accelerometer residuals are drawn once and give a systematic error that turns with heading
  and tilt; every measurement adds noise (the gyro's ARW and accelerometer noise over both
  positions, and the drift change between the positions: random, and the slow noise's).
  Each unit is then scaled so that its expected mean square over the plan's orientations is
  the true RMS squared: what the RMS check is meant to judge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench import model, sensor_noise

FloatArray = NDArray[np.floating[Any]]


def independent_errors(
    rng: np.random.Generator, runs: int, n: int, rms_deg: ArrayLike
) -> FloatArray:
    """(runs, n) independent N(0, rms^2) errors; rms may be one value or one per run."""
    return np.asarray(rms_deg, dtype=np.float64).reshape(-1, 1) * rng.standard_normal((runs, n))


@dataclass(frozen=True)
class UnitSpread:
    """1-sigma of each per-unit residual (from the plan's [unit_spec], taken as the spread of
    units of unknown sign) and of the per-measurement noise (from a unit profile's sensor)."""

    drift_x_dph: float
    drift_y_dph: float
    eta_deg: float
    latitude_deg: float
    accel_bias_g: float
    arw_dpsh: float
    accel_noise_g: float
    drift_change_dph: float
    bias_instability_dph: float = 0.0
    rrw_dphph: float = 0.0

    @classmethod
    def from_plan_and_profile(cls, unit_spec: model.UnitSpec, sensor: Any) -> UnitSpread:
        """From a plan's `unit_spec` and a unit profile's `[sensor]` section."""
        return cls(
            drift_x_dph=unit_spec.residual_drift_x_dph,
            drift_y_dph=unit_spec.residual_drift_y_dph,
            eta_deg=unit_spec.eta_residual_deg,
            latitude_deg=unit_spec.latitude_error_deg,
            accel_bias_g=unit_spec.accel_bias_residual_g,
            arw_dpsh=sensor.arw_dpsh,
            accel_noise_g=sensor.accel_noise_g,
            drift_change_dph=sensor.drift_change_sigma_dph,
            bias_instability_dph=sensor.bias_instability_dph,
            rrw_dphph=sensor.rrw_dphph,
        )


@dataclass(frozen=True, eq=False)
class HeadingDependentModel:
    """Sensitivities (n x 6) of the azimuth error to eps_x, eps_y, eta, latitude, fx, fy at
    each orientation, the 1-sigma of each residual, and the noise 1-sigma per orientation."""

    sensitivities: FloatArray
    residual_sigmas: FloatArray
    noise_sigma_deg: FloatArray

    @classmethod
    def build(
        cls,
        azimuth_deg: ArrayLike,
        pitch_deg: ArrayLike,
        roll_deg: ArrayLike,
        latitude_deg: float,
        spread: UnitSpread,
        sample_s: float,
    ) -> HeadingDependentModel:
        """At the case attitudes of the plan's orientations, in the order they are measured."""
        d_eps_x, d_eps_y = model.drift_sensitivity(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
        d_fx, d_fy = model.specific_force_sensitivity(
            azimuth_deg, pitch_deg, roll_deg, latitude_deg
        )
        index = model.index_error_sensitivity(pitch_deg, roll_deg)
        latitude = model.latitude_sensitivity(azimuth_deg, pitch_deg, roll_deg)
        columns = np.broadcast_arrays(d_eps_x, d_eps_y, index, latitude, d_fx, d_fy)
        white = model.error_budget(
            azimuth_deg,
            pitch_deg,
            roll_deg,
            latitude_deg,
            model.UnitSpec(arw_dpsh=spread.arw_dpsh),
            total_sample_s=2.0 * sample_s,
            accel_noise_g=spread.accel_noise_g,
        ).noise_sigma_deg
        # The drift change d between the positions (random, and the slow noise's change from
        # one window to the other) leaves -d/2 in each half-difference rate.
        change_dph = sensor_noise.drift_change_sigma_dph(
            sample_s,
            sensor_noise.INDEXING_S,
            spread.drift_change_dph,
            spread.bias_instability_dph,
            sensor_noise.rrw_per_sqrt_s(spread.rrw_dphph),
        )
        drift_change = change_dph / 2.0 * np.hypot(d_eps_x, d_eps_y)
        sigmas = np.array(
            [
                spread.drift_x_dph,
                spread.drift_y_dph,
                spread.eta_deg,
                spread.latitude_deg,
                spread.accel_bias_g,
                spread.accel_bias_g,
            ]
        )
        return cls(np.stack(columns, axis=-1), sigmas, np.hypot(white, drift_change))

    @property
    def n(self) -> int:
        return int(self.sensitivities.shape[0])

    def systematic_share(self) -> float:
        """The systematic part's share of the expected mean square, averaged over units."""
        systematic = np.mean((self.sensitivities * self.residual_sigmas) ** 2) * 6
        return float(systematic / (systematic + np.mean(self.noise_sigma_deg**2)))

    def draw(self, rng: np.random.Generator, runs: int, rms_deg: ArrayLike) -> FloatArray:
        """(runs, n) errors, each unit scaled to a true RMS over the orientations of rms_deg."""
        residuals = rng.standard_normal((runs, self.residual_sigmas.size)) * self.residual_sigmas
        systematic = residuals @ self.sensitivities.T
        noise = rng.standard_normal((runs, self.n)) * self.noise_sigma_deg
        expected_ms = np.mean(systematic**2, axis=1) + np.mean(self.noise_sigma_deg**2)
        if not np.all(expected_ms > 0):
            raise ValueError("the error model has neither residuals nor noise")
        scale = np.asarray(rms_deg, dtype=np.float64).reshape(-1) / np.sqrt(expected_ms)
        return scale[:, None] * (systematic + noise)
