"""The forward model against the ICD's words (A.4) and plain geometry of the earth's rotation."""

from types import SimpleNamespace

import numpy as np
import pytest

from bench.model import (
    EARTH_RATE_DPH,
    EARTH_RATE_RAD_S,
    RawMeans,
    UnitParams,
    accel_mean_sigma_g,
    case_frame_from_raw,
    forward_raw,
    gyro_mean_sigma_dph,
    gyro_sample_sigma_dph,
    sensor_means,
)

LATITUDE = 40.0
HORIZONTAL = EARTH_RATE_DPH * np.cos(np.deg2rad(LATITUDE))  # earth rate's north component
UP = EARTH_RATE_DPH * np.sin(np.deg2rad(LATITUDE))  # its upward component


def test_earth_rate_in_deg_per_hour_is_the_icd_rad_per_second_value():
    assert abs(EARTH_RATE_DPH - np.rad2deg(EARTH_RATE_RAD_S) * 3600.0) < 1e-9


def test_level_unit_reads_zero_specific_force_and_nose_up_reads_plus_sin_pitch():
    level = sensor_means(123.0, 0.0, 0.0, LATITUDE, UnitParams())
    for value in (level.ax0, level.ay0, level.ax1, level.ay1):
        assert value == pytest.approx(0.0, abs=1e-15)
    nose_up = sensor_means(123.0, 10.0, 0.0, LATITUDE, UnitParams())
    assert nose_up.ax0 == pytest.approx(np.sin(np.deg2rad(10.0)), abs=1e-15)
    # Position 1 is turned half a revolution: its x axis points the other way.
    assert nose_up.ax1 == pytest.approx(-np.sin(np.deg2rad(10.0)), abs=1e-15)


def test_right_wing_down_puts_the_upward_specific_force_on_minus_y():
    rolled = sensor_means(0.0, 0.0, 20.0, LATITUDE, UnitParams())
    assert rolled.ay0 == pytest.approx(-np.sin(np.deg2rad(20.0)), abs=1e-15)


@pytest.mark.parametrize(
    ("azimuth", "pitch", "gx", "gy"),
    [
        (0.0, 0.0, HORIZONTAL, 0.0),  # x north, y east
        (90.0, 0.0, 0.0, -HORIZONTAL),  # x east, y south
        (180.0, 0.0, -HORIZONTAL, 0.0),  # x south, y west
        (0.0, 90.0, UP, 0.0),  # x straight up, y east
    ],
)
def test_gyro_axes_see_the_earth_rate_along_where_they_point(azimuth, pitch, gx, gy):
    raw = sensor_means(azimuth, pitch, 0.0, LATITUDE, UnitParams())
    assert raw.gx0 == pytest.approx(gx, abs=1e-12)
    assert raw.gy0 == pytest.approx(gy, abs=1e-12)


def test_mounting_and_index_errors_turn_the_sensor_axes_right_handed_about_down():
    mu, eta = 3.0, 0.8
    raw = sensor_means(0.0, 0.0, 0.0, LATITUDE, UnitParams(eta_deg=eta, mu_deg=mu))
    # Turning about +z (down) swings x from north towards east: x at azimuth mu, y at mu + 90.
    assert raw.gx0 == pytest.approx(HORIZONTAL * np.cos(np.deg2rad(mu)), abs=1e-12)
    assert raw.gy0 == pytest.approx(-HORIZONTAL * np.sin(np.deg2rad(mu)), abs=1e-12)
    assert raw.gx1 == pytest.approx(HORIZONTAL * np.cos(np.deg2rad(mu + 180.0 + eta)), abs=1e-12)
    assert raw.gy1 == pytest.approx(-HORIZONTAL * np.sin(np.deg2rad(mu + 180.0 + eta)), abs=1e-12)


def test_constant_drift_and_bias_cancel_and_a_drift_change_leaves_minus_half_of_it():
    attitude = (77.0, 4.0, -6.0, LATITUDE)
    clean = case_frame_from_raw(sensor_means(*attitude, UnitParams()), 0.0, 0.0)
    biased = UnitParams(
        drift_x_dph=2.5,
        drift_y_dph=-1.5,
        accel_bias_x_g=0.01,
        accel_bias_y_g=-0.02,
        drift_change_x_dph=0.04,
        drift_change_y_dph=-0.06,
    )
    case = case_frame_from_raw(sensor_means(*attitude, biased), 0.0, 0.0)
    assert case.wx_dph - clean.wx_dph == pytest.approx(-0.02, abs=1e-12)
    assert case.wy_dph - clean.wy_dph == pytest.approx(0.03, abs=1e-12)
    assert case.specific_force_fx_g == pytest.approx(clean.specific_force_fx_g, abs=1e-15)
    assert case.specific_force_fy_g == pytest.approx(clean.specific_force_fy_g, abs=1e-15)
    # The paper's gravity components are the opposite of the specific force the unit reports.
    assert case.gravity_ax_g == -case.specific_force_fx_g
    assert case.gravity_ax_g == pytest.approx(-np.sin(np.deg2rad(4.0)), abs=1e-15)


def test_angles_and_parameters_broadcast():
    azimuth = np.linspace(0.0, 350.0, 36)
    eta = np.linspace(-1.0, 1.0, 36)
    raw = sensor_means(azimuth, 5.0, 5.0, LATITUDE, UnitParams(eta_deg=eta, drift_x_dph=0.1))
    for values in raw.positions():
        for value in values:
            assert value.shape == (36,)


def test_raw_means_from_and_to_positions():
    position0 = (1.0, 2.0, 0.1, 0.2)
    position1 = SimpleNamespace(gx_dph=-1.0, gy_dph=-2.0, ax_g=-0.1, ay_g=-0.2)
    raw = RawMeans.from_positions(position0, position1)
    assert (raw.gx0, raw.ay0, raw.gx1, raw.ay1) == (1.0, 0.2, -1.0, -0.2)
    assert [tuple(map(float, p)) for p in raw.positions()] == [
        position0,
        (-1.0, -2.0, -0.1, -0.2),
    ]
    with pytest.raises(ValueError, match="4 values"):
        RawMeans.from_positions((1.0, 2.0, 3.0), position0)


def test_noise_sigmas_follow_the_angle_random_walk_definition():
    # 0.01 deg/sqrt(h) over one 1 s sample (1/3600 h) is 0.01 * 60 deg/h; over 36 s, / 6.
    params = UnitParams(arw_dpsh=0.01, accel_noise_g=1e-4, sample_s=36.0)
    assert gyro_sample_sigma_dph(params) == pytest.approx(0.6, rel=1e-12)
    assert gyro_mean_sigma_dph(params) == pytest.approx(0.1, rel=1e-12)
    assert accel_mean_sigma_g(params) == pytest.approx(1e-4 / 6.0, rel=1e-12)
    noise_free = sensor_means(np.zeros(20_000), 3.0, 2.0, LATITUDE, params)
    noisy = forward_raw(np.zeros(20_000), 3.0, 2.0, LATITUDE, params, np.random.default_rng(7))
    # 20,000 draws estimate a sigma to 0.5 % (1-sigma); allow 3 %.
    assert np.std(noisy.gy1 - noise_free.gy1) == pytest.approx(0.1, rel=0.03)
    assert np.std(noisy.ax0 - noise_free.ax0) == pytest.approx(1e-4 / 6.0, rel=0.03)
