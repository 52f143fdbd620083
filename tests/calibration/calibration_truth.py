"""An independent forward model of the two-position RAW means, written from ICD A.4 alone.

It composes full 3x3 frame rotations (no closed forms, nothing shared with bench.model) so the
calibration estimator can be checked against a truth it did not help to build:
- C (NED to case) = R1(roll) R2(pitch) R3(azimuth), R_k the frame rotation about axis k;
- the sensor frame at position k is the case frame turned about +z by mu + index_k,
  index_0 = 0, index_1 = pi + eta;
- at rest the gyros see the earth rate We (cos phi, 0, -sin phi) (NED) plus their drift, the
  accelerometers the specific force (0, 0, -1) g (it points up) plus their bias.
Everything broadcasts over leading axes (units, orientations).
"""

from __future__ import annotations

import numpy as np

from bench.calibration import CalibrationObservation, ChannelSigmas
from bench.model import RawMeans

EARTH_RATE_DPH = 15.0410668761  # ICD part C, used as written


def frame_rotation(axis: int, angle_rad: np.ndarray) -> np.ndarray:
    """Coordinates of a vector in a frame turned by `angle` about `axis` (0 x, 1 y, 2 z)."""
    angle = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*angle.shape, 3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic, so every R_k is right-handed
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = s
    out[..., j, i] = -s
    return out


def ned_to_case(azimuth_deg, pitch_deg, roll_deg) -> np.ndarray:
    psi, theta, gamma = (
        np.radians(np.asarray(a, dtype=float)) for a in (azimuth_deg, pitch_deg, roll_deg)
    )
    return frame_rotation(0, gamma) @ frame_rotation(1, theta) @ frame_rotation(2, psi)


def raw_means(
    azimuth_deg,
    pitch_deg,
    roll_deg,
    latitude_deg,
    *,
    eta_deg=0.0,
    mu_deg=0.0,
    drift_dph=(0.0, 0.0),
    drift_change_dph=(0.0, 0.0),
    bias_g=(0.0, 0.0),
) -> np.ndarray:
    """Noise-free RAW means, last axis (gx0, gy0, ax0, ay0, gx1, gy1, ax1, ay1).

    drift_dph etc. are (..., 2) arrays (x, y); the drift change is added at position 1 only.
    """
    case = ned_to_case(azimuth_deg, pitch_deg, roll_deg)
    phi = np.radians(np.asarray(latitude_deg, dtype=float))
    earth = EARTH_RATE_DPH * np.stack([np.cos(phi), np.zeros_like(phi), -np.sin(phi)], -1)
    force = np.array([0.0, 0.0, -1.0])
    eta, mu = (
        np.radians(np.asarray(eta_deg, dtype=float)),
        np.radians(np.asarray(mu_deg, dtype=float)),
    )
    drift, change, bias = (
        np.asarray(v, dtype=float) for v in (drift_dph, drift_change_dph, bias_g)
    )
    positions = []
    for index, extra in ((0.0, 0.0), (np.pi + eta, 1.0)):
        sensor = frame_rotation(2, mu + index) @ case
        gyro = np.einsum("...ij,...j->...i", sensor, earth)[..., :2] + drift + extra * change
        accel = np.einsum("...ij,j->...i", sensor, force)[..., :2] + bias
        positions += [gyro, accel]
    return np.concatenate(positions, -1)


def mean_sigmas(arw_dpsh: float, accel_noise_g: float, sample_s: float) -> tuple[float, float]:
    """Sigma of one position's mean: ARW A deg/sqrt(h) averaged over T hours gives A/sqrt(T)
    deg/h; the accelerometer's 1 Hz white noise averages down by sqrt(samples)."""
    return arw_dpsh / np.sqrt(sample_s / 3600.0), accel_noise_g / np.sqrt(sample_s)


def add_noise(raw: np.ndarray, gyro_sigma, accel_sigma, rng: np.random.Generator) -> np.ndarray:
    """White noise on each mean; the sigmas broadcast against raw's leading axes."""
    gyro, accel = np.asarray(gyro_sigma, dtype=float), np.asarray(accel_sigma, dtype=float)
    per_channel = np.stack(np.broadcast_arrays(gyro, gyro, accel, accel) * 2, -1)
    return raw + per_channel * rng.standard_normal(raw.shape)


def crlb_deg(plan, latitude_deg, eta_deg, mu_deg, gyro_sigma, accel_sigma) -> tuple[float, float]:
    """Cramer-Rao bounds of (eta, mu) in degrees: inverse Fisher information of the RAW model
    with unknowns (eta, mu, drift x/y, bias x/y), its Jacobian by central finite differences.
    Each sigma is one for both axes or an (x, y) pair."""
    az, pitch, roll = np.array(plan, dtype=float).T
    params = np.array([eta_deg, mu_deg, 0.0, 0.0, 0.0, 0.0])

    def model(p: np.ndarray) -> np.ndarray:
        return raw_means(
            az,
            pitch,
            roll,
            latitude_deg,
            eta_deg=p[0],
            mu_deg=p[1],
            drift_dph=p[2:4],
            bias_g=p[4:6],
        ).ravel()

    steps = np.array([1e-4, 1e-4, 1e-3, 1e-3, 1e-5, 1e-5])
    columns = []
    for i, h in enumerate(steps):
        delta = np.zeros(6)
        delta[i] = h
        columns.append((model(params + delta) - model(params - delta)) / (2 * h))
    jac = np.stack(columns, -1)
    gyro, accel = (
        np.broadcast_to(np.asarray(s, dtype=float), (2,)) for s in (gyro_sigma, accel_sigma)
    )
    sigma = np.tile(np.concatenate([gyro, accel] * 2), len(az))
    weighted = jac / sigma[:, None]
    covariance = np.linalg.inv(weighted.T @ weighted)
    return float(np.sqrt(covariance[0, 0])), float(np.sqrt(covariance[1, 1]))


def observations(
    raw: np.ndarray, plan, latitude_deg, gyro_sigma, accel_sigma
) -> list[CalibrationObservation]:
    """One unit's observations: raw is (orientations, 8)."""
    sigma = ChannelSigmas(
        float(gyro_sigma), float(gyro_sigma), float(accel_sigma), float(accel_sigma)
    )
    return [
        CalibrationObservation(RawMeans(*row), az, pitch, roll, latitude_deg, sigma)
        for row, (az, pitch, roll) in zip(raw, plan, strict=True)
    ]
