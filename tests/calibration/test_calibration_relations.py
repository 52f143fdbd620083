"""The test's own forward model against the ICD, against bench.model, and the half-sum relation
the estimator rests on (derived in bench/calibration.py's docstring), checked numerically."""

from __future__ import annotations

import numpy as np
from calibration_truth import EARTH_RATE_DPH, raw_means
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.calibration import tilted_plan
from bench.model import UnitParams, sensor_means

angles = st.tuples(
    st.floats(0.0, 360.0), st.floats(-15.0, 15.0), st.floats(-15.0, 15.0), st.floats(-80.0, 80.0)
)


def test_truth_model_follows_icd_a4_signs():
    # Level, mu = 0: accelerometers read 0, 0; the gyro x axis points north and sees
    # We cos(phi); position 1 is turned by pi: every reading flips.
    level = raw_means(0.0, 0.0, 0.0, 31.0)
    north = EARTH_RATE_DPH * np.cos(np.radians(31.0))
    np.testing.assert_allclose(level, [north, 0, 0, 0, -north, 0, 0, 0], atol=1e-12)
    # Nose up by 10 deg: ax_g = +sin(pitch) (ICD A.4).
    assert np.isclose(raw_means(0.0, 10.0, 0.0, 31.0)[2], np.sin(np.radians(10.0)), atol=1e-15)
    # Heading east at level: the x axis sees no earth rate, +y points south: -We cos(phi).
    np.testing.assert_allclose(raw_means(90.0, 0.0, 0.0, 31.0)[:2], [0, -north], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(angles, st.floats(-1.0, 1.0), st.floats(-5.0, 5.0))
def test_truth_model_agrees_with_bench_model(attitude, eta, mu):
    # A cross-check between two independent derivations (3x3 compositions vs closed forms).
    drift, change, bias = (0.05, -0.03), (0.004, 0.002), (1e-4, -2e-4)
    ours = raw_means(
        *attitude, eta_deg=eta, mu_deg=mu, drift_dph=drift, drift_change_dph=change, bias_g=bias
    )
    params = UnitParams(
        eta_deg=eta,
        mu_deg=mu,
        drift_x_dph=drift[0],
        drift_y_dph=drift[1],
        drift_change_x_dph=change[0],
        drift_change_y_dph=change[1],
        accel_bias_x_g=bias[0],
        accel_bias_y_g=bias[1],
    )
    theirs = sensor_means(*attitude, params)
    p0, p1 = theirs.positions()
    np.testing.assert_allclose(ours, np.array([*p0, *p1], dtype=float), rtol=0, atol=1e-11)


@settings(max_examples=60, deadline=None)
@given(angles, st.floats(-1.0, 1.0), st.floats(-5.0, 5.0))
def test_half_sum_is_bias_plus_tan_half_eta_times_turned_half_difference(attitude, eta, mu):
    bias = np.array([[0.05, -0.03], [1e-4, -2e-4]])  # gyro (dph), accel (g)
    raw = raw_means(*attitude, eta_deg=eta, mu_deg=mu, drift_dph=bias[0], bias_g=bias[1])
    x0, x1 = raw[:4].reshape(2, 2), raw[4:].reshape(2, 2)
    s, d = (x0 + x1) / 2, (x0 - x1) / 2
    turned = np.stack([-d[:, 1], d[:, 0]], -1)
    # Exact relation, any eta.
    np.testing.assert_allclose(s, bias + np.tan(np.radians(eta) / 2) * turned, atol=1e-12)
    # The issue's first-order form with u = position 0's noise-free vector: error O(eta^2 |u|).
    u = x0 - bias
    first_order = bias + np.radians(eta) / 2 * np.stack([-u[:, 1], u[:, 0]], -1)
    scale = np.abs(u).max(axis=1, keepdims=True)
    assert np.all(np.abs(s - first_order) <= np.radians(eta) ** 2 * scale + 1e-12)


def test_half_difference_is_case_vector_turned_by_alpha():
    # d = cos(eta/2) R(alpha) v with alpha = mu + eta/2, R a frame rotation (ICD part C step 2
    # undoes it): build v from the truth model with eta = mu = 0 at position 0.
    eta, mu = 0.3, -0.4
    attitude = (123.0, 7.0, -9.0, 31.0)
    v = raw_means(*attitude)[:4].reshape(2, 2)
    raw = raw_means(*attitude, eta_deg=eta, mu_deg=mu)
    d = (raw[:4] - raw[4:]).reshape(2, 2) / 2
    a = np.radians(mu + eta / 2)
    rotation = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    np.testing.assert_allclose(d, np.cos(np.radians(eta / 2)) * v @ rotation.T, atol=1e-12)


def test_tilted_plan_has_the_tilt_and_directions_asked_for():
    plan = tilted_plan(8, 10.0, 4)
    assert len(plan) == 12
    force = np.array([raw_means(*o, 31.0)[2:4] for o in plan])  # mu = 0: case frame
    tilt = np.degrees(np.arcsin(np.hypot(force[:, 0], force[:, 1])))
    np.testing.assert_allclose(tilt, [10.0] * 8 + [0.0] * 4, atol=1e-9)
    direction = np.degrees(np.arctan2(force[:8, 1], force[:8, 0]))
    gap = (direction - np.arange(8) * 45.0 + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(gap, 0.0, atol=1e-9)
    assert len({round(o[0], 6) for o in plan[:8]}) == 8  # the headings differ too
