"""The estimator's scatter against the Cramer-Rao bound, on simulated units (independent
forward model, realistic noise). Seeds are fixed; the limits hold for almost every seed."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_truth import (
    EARTH_RATE_DPH,
    add_noise,
    crlb_deg,
    mean_sigmas,
    observations,
    raw_means,
)

from bench.calibration import estimate_calibration, tilted_plan

LATITUDE = 31.0
PLAN = tilted_plan(8, 10.0, 4)  # the calibration plan: 8 tilted by 10 deg, 4 level headings
SAMPLE_S = 50.0
ACCEL_NOISE_G = 5e-5  # one 1 Hz sample


def simulate_units(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """n units at once: random eta, mu, drift, bias and ARW; RAW means (n, orientations, 8)."""
    eta = rng.uniform(-0.3, 0.3, (n, 1))
    mu = rng.uniform(-0.5, 0.5, (n, 1))
    drift = rng.normal(0.0, 0.05, (n, 1, 2))
    bias = rng.normal(0.0, 1e-4, (n, 1, 2))
    arw = rng.uniform(0.001, 0.003, (n, 1))
    gyro_sigma, accel_sigma = mean_sigmas(arw, ACCEL_NOISE_G, SAMPLE_S)
    az, pitch, roll = np.array(PLAN).T
    clean = raw_means(
        az, pitch, roll, LATITUDE, eta_deg=eta, mu_deg=mu, drift_dph=drift, bias_g=bias
    )
    return {
        "raw": add_noise(clean, gyro_sigma, accel_sigma, rng),
        "eta": eta[:, 0],
        "mu": mu[:, 0],
        "drift_x": drift[:, 0, 0],
        "bias_x": bias[:, 0, 0],
        "gyro_sigma": gyro_sigma[:, 0],
        "accel_sigma": np.full(n, accel_sigma),
    }


def test_calibration_plan_recovers_eta_and_mu_near_the_bound():
    units = simulate_units(np.random.default_rng(2024), 1)
    gyro, accel = units["gyro_sigma"][0], units["accel_sigma"][0]
    result = estimate_calibration(observations(units["raw"][0], PLAN, LATITUDE, gyro, accel))
    eta_bound, mu_bound = crlb_deg(PLAN, LATITUDE, units["eta"][0], units["mu"][0], gyro, accel)
    assert result.eta_separable, result.message
    assert abs(result.eta_deg.value - units["eta"][0]) < 3 * result.eta_deg.sigma
    assert abs(result.mu_deg.value - units["mu"][0]) < 3 * result.mu_deg.sigma
    assert 0.999 * eta_bound <= result.eta_deg.sigma < 1.2 * eta_bound
    assert 0.999 * mu_bound <= result.mu_deg.sigma < 1.2 * mu_bound
    # The bound the estimator reports is the one the test derives by finite differences.
    assert result.eta_crlb_deg == pytest.approx(eta_bound, rel=1e-4)
    assert result.mu_crlb_deg == pytest.approx(mu_bound, rel=1e-4)


def test_monte_carlo_over_units_is_unbiased_and_efficient():
    n = 240
    units = simulate_units(np.random.default_rng(99), n)
    rows = []
    for i in range(n):
        gyro, accel = units["gyro_sigma"][i], units["accel_sigma"][i]
        result = estimate_calibration(observations(units["raw"][i], PLAN, LATITUDE, gyro, accel))
        bounds = crlb_deg(PLAN, LATITUDE, units["eta"][i], units["mu"][i], gyro, accel)
        eta, mu = result.eta_deg, result.mu_deg
        rows.append(
            [
                eta.value - units["eta"][i],
                mu.value - units["mu"][i],
                eta.sigma,
                mu.sigma,
                *bounds,
                result.eta_mu_covariance_deg2 / (eta.sigma * mu.sigma),
                (result.drift_x_dph.value - units["drift_x"][i]) / result.drift_x_dph.sigma,
                (result.accel_bias_x_g.value - units["bias_x"][i]) / result.accel_bias_x_g.sigma,
            ]
        )
    eta_err, mu_err, eta_sigma, mu_sigma, eta_bound, mu_bound, corr, drift_z, bias_z = np.array(
        rows
    ).T
    for err, sigma, bound in ((eta_err, eta_sigma, eta_bound), (mu_err, mu_sigma, mu_bound)):
        spread = err.std(ddof=1)
        assert abs(err.mean()) < 2.5 * spread / np.sqrt(n)  # unbiased
        # Efficient: the scatter is at the bound (RMS over units, whose noise differs).
        assert 0.85 < spread / np.sqrt(np.mean(bound**2)) < 1.2
        # Honest: the reported sigma is the bound (never below it; above it only for the few
        # units whose residuals refute the noise model at 1 %) and describes the errors.
        ratio = sigma / bound
        assert np.all(ratio > 0.999) and np.mean(ratio > 1.001) < 0.06
        assert np.median(ratio) == pytest.approx(1.0, abs=1e-3)
        assert 0.85 < (err / sigma).std(ddof=1) < 1.15
    # mu = alpha - eta/2 inherits eta's error: the reported correlation is what happens.
    assert np.corrcoef(eta_err, mu_err)[0, 1] == pytest.approx(corr.mean(), abs=0.1)
    for z in (drift_z, bias_z):
        assert abs(z.mean()) < 2.5 / np.sqrt(n) and 0.85 < z.std(ddof=1) < 1.15


def test_level_only_plan_gives_alpha_with_an_honest_sigma():
    # Refused for eta, but alpha = mu + eta/2 is still estimated; its scatter over units is
    # sigma_d / (We cos phi) / sqrt(4 headings), sigma_d = sigma / sqrt(2) (gyros only).
    level = tilted_plan(0, 0.0, 4)
    n = 200
    rng = np.random.default_rng(5)
    eta, mu = rng.uniform(-0.3, 0.3, n), rng.uniform(-0.5, 0.5, n)
    gyro, accel = mean_sigmas(0.002, ACCEL_NOISE_G, SAMPLE_S)
    az, pitch, roll = np.array(level).T
    clean = raw_means(az, pitch, roll, LATITUDE, eta_deg=eta[:, None], mu_deg=mu[:, None])
    raw = add_noise(clean, gyro, accel, rng)
    errors, sigmas = [], []
    for i in range(n):
        result = estimate_calibration(observations(raw[i], level, LATITUDE, gyro, accel))
        assert not result.eta_separable and result.eta_deg is None
        errors.append(result.alpha_deg.value - (mu[i] + eta[i] / 2))
        sigmas.append(result.alpha_deg.sigma)
    horizontal = EARTH_RATE_DPH * np.cos(np.radians(LATITUDE))
    expected = np.degrees(gyro / np.sqrt(2) / horizontal / 2)
    errors = np.array(errors)
    assert abs(errors.mean()) < 2.5 * errors.std(ddof=1) / np.sqrt(n)
    assert 0.85 < errors.std(ddof=1) / expected < 1.2
    assert np.median(sigmas) == pytest.approx(expected, rel=1e-3)
