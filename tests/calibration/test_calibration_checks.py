"""The calibration's own checks on known inputs: limits derived here (closed forms, the
independent finite-difference bound, zlib's crc32 of the ICD's 16 bytes), and a seeded Monte
Carlo of correctly modelled units for the chi-square's degrees of freedom."""

from __future__ import annotations

import dataclasses
import math
import struct
import zlib
from statistics import NormalDist

import numpy as np
import pytest
from calibration_truth import add_noise, crlb_deg, mean_sigmas, observations, raw_means
from scipy.stats import chi2

from bench.calibration import Estimate, estimate_calibration, tilted_plan
from bench.calibration_checks import (
    CalibrationOutcome,
    StoredCalibration,
    calibration_checks,
)
from bench.run.checks import verdict

LATITUDE = 31.0
PLAN = tilted_plan(8, 10.0, 4)  # the calibration plan: 8 tilted by 10 deg, 4 level headings
LEVEL = tilted_plan(0, 0.0, 4)
GYRO_SIGMA, ACCEL_SIGMA = mean_sigmas(0.002, 5e-5, 50.0)
ETA, MU = 0.3, 0.02


def unit_raw(plan, eta=ETA, mu=MU) -> np.ndarray:
    az, pitch, roll = np.array(plan, dtype=float).T
    return raw_means(az, pitch, roll, LATITUDE, eta_deg=eta, mu_deg=mu, drift_dph=(0.6, -0.9))


def estimate(raw, plan=PLAN):
    return estimate_calibration(observations(raw, plan, LATITUDE, GYRO_SIGMA, ACCEL_SIGMA))


def judged(result, stored=None) -> dict:
    return {c.name: c for c in calibration_checks(CalibrationOutcome(result, stored))}


def crc32_of(eta_deg: float, mu_deg: float) -> int:
    """ICD A.6: the crc32 of the 16 stored bytes, `<dd` eta, mu."""
    return zlib.crc32(struct.pack("<dd", eta_deg, mu_deg))


def test_noise_free_data_pass_every_check_at_the_independent_bounds():
    result = estimate(unit_raw(PLAN))
    checks = judged(result)
    eta_bound, mu_bound = crlb_deg(PLAN, LATITUDE, ETA, MU, GYRO_SIGMA, ACCEL_SIGMA)
    assert checks["eta_sigma_deg"].limit == pytest.approx(1.5 * eta_bound, rel=1e-4)
    assert checks["mu_sigma_deg"].limit == pytest.approx(1.5 * mu_bound, rel=1e-4)
    # Without noise the residuals are zero, whatever the sigmas said.
    assert checks["residual_chi2"].value == pytest.approx(0.0, abs=1e-9)
    assert checks["outlier_orientations"].value == 0
    assert checks["write_read_back"].outcome == "skipped"
    assert verdict(list(checks.values())) == "pass"


@pytest.mark.parametrize(("factor", "outcome"), [(1.5, "pass"), (1.5 * (1 + 1e-9), "fail")])
def test_a_sigma_fails_beyond_one_and_a_half_times_its_bound(factor, outcome):
    result = estimate(unit_raw(PLAN))
    for name, field, bound in (
        ("eta_sigma_deg", "eta_deg", result.eta_crlb_deg),
        ("mu_sigma_deg", "mu_deg", result.mu_crlb_deg),
    ):
        wider = dataclasses.replace(result, **{field: Estimate(0.1, factor * bound)})
        assert judged(wider)[name].outcome == outcome


def test_chi_square_limit_is_the_quantile_of_its_degrees_of_freedom():
    result = estimate(unit_raw(PLAN))
    # Two degrees of freedom: chi-square is exponential with mean 2, P(> x) = exp(-x / 2).
    two = -2.0 * math.log(1.0 - 0.999)
    # One: the square of a standard normal, P(> x) = P(|z| > sqrt(x)).
    one = NormalDist().inv_cdf(1.0 - 0.001 / 2) ** 2
    for dof, limit in ((2, two), (1, one)):
        for value, outcome in ((limit * (1 - 1e-6), "pass"), (limit * (1 + 1e-6), "fail")):
            shaped = dataclasses.replace(result, residual_chi2=value, residual_dof=dof)
            check = judged(shaped)["residual_chi2"]
            assert check.limit == pytest.approx(limit, rel=1e-9)
            assert check.outcome == outcome
    nothing_left = dataclasses.replace(result, residual_dof=0)
    assert judged(nothing_left)["residual_chi2"].outcome == "skipped"


def test_residual_chi_square_of_modelled_units_follows_its_degrees_of_freedom():
    # Half-sums: 4 per orientation less 5 parameters (eta, 2 drifts, 2 biases); angles: one
    # per horizontal vector (12 gyro, 8 accelerometer: level has no horizontal gravity) less
    # alpha. Then chi-square has mean dof and exceeds its 90 % quantile one time in ten.
    n_tilted, n_level = 8, 4
    dof = (4 * (n_tilted + n_level) - 5) + (2 * n_tilted + n_level - 1)
    rng = np.random.default_rng(1234)
    n = 300
    clean = unit_raw(PLAN)
    values = []
    for _ in range(n):
        result = estimate(add_noise(clean, GYRO_SIGMA, ACCEL_SIGMA, rng))
        assert result.residual_dof == dof
        values.append(result.residual_chi2)
    values = np.array(values)
    assert abs(values.mean() - dof) < 3 * math.sqrt(2 * dof / n)
    above = float(np.mean(values > chi2.ppf(0.9, dof)))
    assert abs(above - 0.1) < 3 * math.sqrt(0.1 * 0.9 / n)


def test_an_outlier_fails_and_is_named_with_its_attitude():
    rng = np.random.default_rng(7)
    raw = add_noise(unit_raw(PLAN), GYRO_SIGMA, ACCEL_SIGMA, rng)
    assert judged(estimate(raw))["outlier_orientations"].outcome == "pass"
    raw[3, 2] += 12 * ACCEL_SIGMA  # ax at position 0 of orientation 3
    check = judged(estimate(raw))["outlier_orientations"]
    az, pitch, roll = PLAN[3]
    assert (check.value, check.outcome) == (1.0, "fail")
    assert check.detail.startswith(f"#3 (az {az:g}, pitch {pitch:g}, roll {roll:g})")


def test_write_read_back_compares_the_crc32_of_what_was_written():
    result = estimate(unit_raw(PLAN))
    eta, mu = result.eta_deg.value, result.mu_deg.value
    expected = crc32_of(eta, mu)
    held = StoredCalibration(expected, {"eta_deg": eta, "mu_deg": mu, "crc32": expected}, "")
    other = crc32_of(eta, 0.0)
    wrong = StoredCalibration(expected, {"eta_deg": eta, "mu_deg": 0.0, "crc32": other}, "")
    refused = StoredCalibration(expected, None, "SET_CAL refused: NAK CAL_WRITE_FAILED")
    assert judged(result, held)["write_read_back"].outcome == "pass"
    assert judged(result, wrong)["write_read_back"].outcome == "fail"
    check = judged(result, refused)["write_read_back"]
    assert (check.value, check.limit, check.outcome) == (None, expected, "fail")
    assert verdict(list(judged(result, refused).values())) == "fail"


def test_a_plan_that_cannot_separate_eta_fails_its_sigma_checks():
    result = estimate(unit_raw(LEVEL), LEVEL)
    checks = judged(result)
    assert checks["eta_sigma_deg"].outcome == checks["mu_sigma_deg"].outcome == "fail"
    assert "not separable" in checks["eta_sigma_deg"].detail
    assert checks["write_read_back"].outcome == "skipped"
