"""ICD part C inverts the forward model exactly; the printed eq. (9) does not."""

import numpy as np
import pytest

from bench.model import (
    UnitParams,
    azimuth_error_deg,
    case_frame_from_raw,
    sensor_means,
    solve,
    solve_printed_eq9,
)


def random_attitudes(rng: np.random.Generator, n: int, tilt: float) -> tuple[np.ndarray, ...]:
    return (
        rng.uniform(0.0, 360.0, n),
        rng.uniform(-tilt, tilt, n),
        rng.uniform(-tilt, tilt, n),
        rng.uniform(-80.0, 80.0, n),
    )


def test_round_trip_over_100k_attitudes_is_exact_to_1e_9_degree():
    rng = np.random.default_rng(20240611)
    n = 100_000
    azimuth, pitch, roll, latitude = random_attitudes(rng, n, tilt=80.0)
    # Calibration equal to the unit's true eta and mu, inside SET_CAL's ranges; constant drift
    # and bias of any size must cancel.
    params = UnitParams(
        eta_deg=rng.uniform(-1.0, 1.0, n),
        mu_deg=rng.uniform(-5.0, 5.0, n),
        drift_x_dph=rng.normal(0.0, 1.0, n),
        drift_y_dph=rng.normal(0.0, 1.0, n),
        accel_bias_x_g=rng.normal(0.0, 1e-3, n),
        accel_bias_y_g=rng.normal(0.0, 1e-3, n),
    )
    raw = sensor_means(azimuth, pitch, roll, latitude, params)
    attitude = solve(raw, latitude, params.eta_deg, params.mu_deg)
    assert attitude.azimuth_deg.shape == (n,)
    assert np.all((attitude.azimuth_deg >= 0.0) & (attitude.azimuth_deg < 360.0))
    assert np.max(np.abs(azimuth_error_deg(attitude.azimuth_deg, azimuth))) < 1e-9
    assert np.max(np.abs(attitude.pitch_deg - pitch)) < 1e-9
    assert np.max(np.abs(attitude.roll_deg - roll)) < 1e-9


def test_at_level_the_solution_is_the_papers_eq_10_in_the_right_quadrant():
    azimuth = np.arange(0.5, 360.0, 15.0)
    latitude = 35.0
    raw = sensor_means(azimuth, 0.0, 0.0, latitude, UnitParams())
    # Eq. (10) on the half-differences, computed here by hand (eta = mu = 0).
    wx, wy = (raw.gx0 - raw.gx1) / 2, (raw.gy0 - raw.gy1) / 2
    eq10 = np.rad2deg(np.arctan2(-wy, wx)) % 360.0
    solved = solve(raw, latitude, 0.0, 0.0).azimuth_deg
    assert np.max(np.abs(azimuth_error_deg(solved, eq10))) < 1e-12
    assert np.max(np.abs(azimuth_error_deg(solved, azimuth))) < 1e-12


def test_printed_eq9_is_wrong_by_180_degrees_where_the_mended_one_is_right():
    # Facing east at level on the equator: the printed sign error alone flips east to west.
    raw = sensor_means(90.0, 0.0, 0.0, 0.0, UnitParams())
    assert solve(raw, 0.0, 0.0, 0.0).azimuth_deg == pytest.approx(90.0, abs=1e-12)
    # Exactly half a turn: its sign is the wrap's choice at the edge, not the misprint's.
    printed_error = azimuth_error_deg(solve_printed_eq9(raw, 0.0, 0.0, 0.0), 90.0)
    assert abs(printed_error) == pytest.approx(180.0, abs=1e-9)


def test_printed_eq9_misses_by_up_to_180_degrees_over_headings_and_tilts():
    rng = np.random.default_rng(3)
    azimuth, pitch, roll, latitude = random_attitudes(rng, 5_000, tilt=15.0)
    raw = sensor_means(azimuth, pitch, roll, latitude, UnitParams())
    printed = np.abs(azimuth_error_deg(solve_printed_eq9(raw, latitude, 0.0, 0.0), azimuth))
    mended = np.abs(azimuth_error_deg(solve(raw, latitude, 0.0, 0.0).azimuth_deg, azimuth))
    assert printed.max() > 179.0
    assert np.median(printed) > 45.0
    assert mended.max() < 1e-9


def test_printed_eq9_does_not_even_reduce_to_eq_10_at_level_off_the_equator():
    # Its denominator adds We sin(phi) without the factor ax, which is 0 at level.
    raw = sensor_means(0.0, 0.0, 0.0, 45.0, UnitParams())
    assert solve(raw, 45.0, 0.0, 0.0).azimuth_deg == pytest.approx(0.0, abs=1e-12)
    assert solve_printed_eq9(raw, 45.0, 0.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    facing_east = sensor_means(90.0, 0.0, 0.0, 45.0, UnitParams())
    # Printed: atan2(-We cos(phi), We sin(phi)) = -45 deg at phi = 45, instead of +90.
    assert solve_printed_eq9(facing_east, 45.0, 0.0, 0.0) == pytest.approx(315.0, abs=1e-9)


def test_float32_solve_agrees_with_float64_to_1e_4_degree_for_tilts_up_to_15():
    rng = np.random.default_rng(11)
    n = 50_000
    azimuth, pitch, roll, latitude = random_attitudes(rng, n, tilt=15.0)
    eta, mu = rng.uniform(-1.0, 1.0, n), rng.uniform(-5.0, 5.0, n)
    raw = sensor_means(azimuth, pitch, roll, latitude, UnitParams(eta_deg=eta, mu_deg=mu))
    single = solve(raw, latitude, eta, mu, dtype=np.float32)
    double = solve(raw, latitude, eta, mu)
    assert single.azimuth_deg.dtype == np.float32
    assert case_frame_from_raw(raw, eta, mu, dtype=np.float32).wx_dph.dtype == np.float32
    azimuth_gap = np.abs(azimuth_error_deg(single.azimuth_deg, double.azimuth_deg))
    print(f"float32 vs float64: max azimuth difference {azimuth_gap.max():.2e} deg")
    assert azimuth_gap.max() < 1e-4
    # Float32 really rounds: the answers are not float64 ones in disguise.
    assert azimuth_gap.max() > 1e-7
    assert np.max(np.abs(single.pitch_deg - double.pitch_deg)) < 1e-4
    assert np.max(np.abs(single.roll_deg - double.roll_deg)) < 1e-4
    assert np.all((single.azimuth_deg >= 0.0) & (single.azimuth_deg < 360.0))


def test_azimuth_that_rounds_to_360_is_reported_as_0():
    # Just west of north: float32 arithmetic rounds 359.99999... to 360, which A.6 sends as 0.
    raw = sensor_means(359.999999, 0.0, 0.0, 30.0, UnitParams())
    single = solve(raw, 30.0, 0.0, 0.0, dtype=np.float32).azimuth_deg
    assert single == 0.0
    assert solve(raw, 30.0, 0.0, 0.0).azimuth_deg == pytest.approx(359.999999, abs=1e-9)


def test_only_float32_and_float64_are_offered():
    raw = sensor_means(0.0, 0.0, 0.0, 30.0, UnitParams())
    with pytest.raises(ValueError, match="float32 or float64"):
        solve(raw, 30.0, 0.0, 0.0, dtype=np.float16)
