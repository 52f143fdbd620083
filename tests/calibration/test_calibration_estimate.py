"""The estimator on data from the test's own forward model: exactness without noise, refusals,
outliers, noise scaling and the JSON form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from calibration_truth import EARTH_RATE_DPH, add_noise, mean_sigmas, observations, raw_means
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.calibration import EtaPrior, GeometryError, estimate_calibration, tilted_plan
from bench.model import RawMeans

LATITUDE = 31.0
PLAN = tilted_plan(8, 10.0, 4)
LEVEL = tilted_plan(0, 0.0, 4)
GYRO_SIGMA, ACCEL_SIGMA = mean_sigmas(0.002, 5e-5, 50.0)
DRIFT, BIAS = np.array([0.05, -0.04]), np.array([1e-4, -0.7e-4])


def unit_raw(plan, eta, mu, *, change=(0.0, 0.0)) -> np.ndarray:
    az, pitch, roll = np.array(plan, dtype=float).T
    return raw_means(
        az,
        pitch,
        roll,
        LATITUDE,
        eta_deg=eta,
        mu_deg=mu,
        drift_dph=DRIFT,
        drift_change_dph=change,
        bias_g=BIAS,
    )


def estimate(raw, plan=PLAN, gyro=GYRO_SIGMA, accel=ACCEL_SIGMA, **kwargs):
    return estimate_calibration(observations(raw, plan, LATITUDE, gyro, accel), **kwargs)


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-5.0, 5.0))
def test_noise_free_data_give_every_parameter_exactly(eta, mu):
    # Over the whole SET_CAL range of eta: no linearisation bias, so no iteration is needed.
    result = estimate(unit_raw(PLAN, eta, mu))
    assert result.eta_separable, result.message
    assert result.eta_deg.value == pytest.approx(eta, abs=1e-9)
    assert result.mu_deg.value == pytest.approx(mu, abs=1e-9)
    assert result.alpha_deg.value == pytest.approx(mu + eta / 2, abs=1e-9)
    estimated = [
        result.drift_x_dph,
        result.drift_y_dph,
        result.accel_bias_x_g,
        result.accel_bias_y_g,
    ]
    np.testing.assert_allclose([e.value for e in estimated], [*DRIFT, *BIAS], atol=1e-10)
    assert result.outliers == ()


def test_constant_drift_change_leaves_eta_exact_and_shifts_the_drift():
    # With a drift change c at position 1, s = drift + c/2 + t J (d + c/2) with d the measured
    # half-difference, so the fitted offset is drift + (I + t J) c / 2 and eta is untouched.
    eta, change = 0.25, np.array([0.01, -0.006])
    result = estimate(unit_raw(PLAN, eta, 0.1, change=change))
    t = math.tan(math.radians(eta) / 2)
    expected = DRIFT + (change + t * np.array([-change[1], change[0]])) / 2
    assert result.eta_deg.value == pytest.approx(eta, abs=1e-9)
    np.testing.assert_allclose(
        [result.drift_x_dph.value, result.drift_y_dph.value], expected, atol=1e-10
    )


def test_level_only_plan_refuses_eta_but_gives_alpha():
    eta, mu = 0.2, -0.3
    result = estimate(unit_raw(LEVEL, eta, mu), LEVEL)
    assert not result.eta_separable
    assert result.eta_deg is None and result.mu_deg is None and result.mu_source is None
    assert "not separable" in result.message and "tilted" in result.message
    assert result.alpha_deg.value == pytest.approx(mu + eta / 2, abs=1e-9)
    # Only the gyros see a horizontal vector, |v| = We cos(phi) at every heading; each angle
    # has sigma sigma_d / |v| with sigma_d = sigma / sqrt(2), and 4 of them average.
    horizontal = EARTH_RATE_DPH * math.cos(math.radians(LATITUDE))
    expected_sigma = math.degrees(GYRO_SIGMA / math.sqrt(2) / horizontal / 2)
    assert result.alpha_deg.sigma == pytest.approx(expected_sigma, rel=1e-6)
    # The drifts and biases are still fitted (the gyro bounds eta weakly, ~0.05 deg).
    assert result.eta_crlb_deg > 0.01
    assert result.accel_bias_x_g.value == pytest.approx(BIAS[0], abs=1e-9)


def test_level_only_plan_with_a_known_eta_gives_mu():
    eta, mu = 0.2, -0.3
    prior = EtaPrior(eta_deg=0.2, sigma_deg=0.004)
    result = estimate(unit_raw(LEVEL, eta, mu), LEVEL, eta_prior=prior)
    assert result.eta_deg is None and result.mu_source == "eta_prior"
    assert result.mu_deg.value == pytest.approx(mu, abs=1e-9)
    assert result.mu_deg.sigma == pytest.approx(math.hypot(result.alpha_deg.sigma, 0.002))


def test_single_orientation_is_refused_and_still_gives_alpha():
    eta, mu = 0.1, 0.4
    result = estimate(unit_raw(PLAN[:1], eta, mu), PLAN[:1])
    assert not result.eta_separable and "single orientation" in result.message
    assert result.drift_x_dph is None and result.eta_crlb_deg is None
    assert result.alpha_deg.value == pytest.approx(mu + eta / 2, abs=1e-9)
    assert math.isfinite(result.alpha_deg.sigma) and result.alpha_deg.sigma > 0


def test_tilts_in_one_direction_are_refused_opposite_tilts_accepted():
    same = [(0.0, 10.0, 0.0), (90.0, 10.0, 0.0), *LEVEL]
    refused = estimate(unit_raw(same, 0.2, 0.1), same)
    assert not refused.eta_separable and "apart" in refused.message
    # Nose up and nose down: d changes sign, so s1 - s2 = 2 t J d separates t from the bias.
    opposite = [(0.0, 10.0, 0.0), (90.0, -10.0, 0.0), *LEVEL]
    accepted = estimate(unit_raw(opposite, 0.2, 0.1), opposite)
    assert accepted.eta_separable, accepted.message
    assert accepted.eta_deg.value == pytest.approx(0.2, abs=1e-9)


def test_too_noisy_accelerometers_fail_the_information_test():
    result = estimate(unit_raw(PLAN, 0.2, 0.1), accel=100 * ACCEL_SIGMA)
    assert not result.eta_separable
    assert "Cramer-Rao bound" in result.message
    assert result.eta_crlb_deg > 0.01


def test_a_spike_in_one_channel_flags_that_orientation():
    rng = np.random.default_rng(7)
    raw = add_noise(unit_raw(PLAN, 0.2, 0.1), GYRO_SIGMA, ACCEL_SIGMA, rng)
    clean = estimate(raw)
    raw[3, 2] += 12 * ACCEL_SIGMA  # ax at position 0 of orientation 3
    result = estimate(raw)
    assert clean.outliers == () and result.outliers == (3,)
    # The half-sum carries half the spike, 6 sigma of a mean = 6 sqrt(2) sigma of a half-sum,
    # less the part the fit absorbs (the row's leverage, about 1/12 for 12 orientations).
    moved = (
        result.residuals[3].half_sum_normalized["ax_g"]
        - clean.residuals[3].half_sum_normalized["ax_g"]
    )
    assert 0.8 * 6 * math.sqrt(2) < moved < 6 * math.sqrt(2)


def test_noise_larger_than_declared_scales_the_sigmas_up():
    rng = np.random.default_rng(11)
    raw = add_noise(unit_raw(PLAN, 0.2, 0.1), GYRO_SIGMA, 3 * ACCEL_SIGMA, rng)
    result = estimate(raw)
    assert 2.0 < result.sigma_scale["accel"] < 4.0
    assert result.sigma_scale["gyro"] < 1.6
    # eta rests on the accelerometers: its sigma grows with their scale, the bound does not.
    ratio = result.eta_deg.sigma / result.eta_crlb_deg
    assert ratio == pytest.approx(result.sigma_scale["accel"], rel=0.05)


def test_as_dict_is_strict_json_with_the_documented_keys():
    rng = np.random.default_rng(3)
    raw = add_noise(unit_raw(PLAN, 0.2, 0.1), GYRO_SIGMA, ACCEL_SIGMA, rng)
    for result, plan in ((estimate(raw), PLAN), (estimate(raw[8:], LEVEL), LEVEL)):
        data = json.loads(json.dumps(result.as_dict(), allow_nan=False))
        for key in (
            "eta_deg",
            "mu_deg",
            "eta_sigma_deg",
            "mu_sigma_deg",
            "eta_crlb_deg",
            "mu_crlb_deg",
            "alpha_deg",
            "alpha_sigma_deg",
            "drift_x_dph",
            "drift_x_sigma_dph",
            "accel_bias_y_g",
            "accel_bias_y_sigma_g",
            "eta_separable",
            "message",
        ):
            assert key in data
        assert len(data["orientations"]) == data["n_orientations"] == len(plan)
    assert data["eta_deg"] is None and data["alpha_deg"] is not None


def test_nothing_to_estimate_and_bad_numbers_raise():
    with pytest.raises(GeometryError, match="no observations"):
        estimate_calibration([])
    # At the pole at level neither the earth rate nor gravity has a horizontal part.
    pole = observations(np.zeros((1, 8)), [(0.0, 0.0, 0.0)], 90.0, GYRO_SIGMA, ACCEL_SIGMA)
    with pytest.raises(GeometryError, match="alpha cannot be estimated"):
        estimate_calibration(pole)
    raw = unit_raw(PLAN[:2], 0.2, 0.1)
    bad = observations(raw, PLAN[:2], LATITUDE, GYRO_SIGMA, ACCEL_SIGMA)
    bad[1] = type(bad[1])(RawMeans(*[math.nan] * 8), *PLAN[1], LATITUDE, bad[1].sigma)
    with pytest.raises(ValueError, match="observation 1"):
        estimate_calibration(bad)
    with pytest.raises(ValueError, match="sigma"):
        estimate(raw, PLAN[:2], gyro=0.0)
    with pytest.raises(ValueError, match="eta_prior"):
        estimate(raw, PLAN[:2], eta_prior=EtaPrior(math.nan, 0.01))
