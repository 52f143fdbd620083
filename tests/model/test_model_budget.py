"""Error sensitivities against central finite differences of the full model (forward, then
solve), the paper's figure 3 numbers, and a Monte Carlo of the noisy forward model."""

from dataclasses import replace

import numpy as np
import pytest

from bench.model import (
    EARTH_RATE_DPH,
    RawMeans,
    UnitParams,
    UnitSpec,
    azimuth_error_deg,
    drift_sensitivity,
    error_budget,
    forward_raw,
    index_error_sensitivity,
    latitude_sensitivity,
    noise_floor_deg,
    sensor_means,
    solve,
    specific_force_sensitivity,
)

RNG = np.random.default_rng(5)
N = 400
AZIMUTH = RNG.uniform(0.0, 360.0, N)
PITCH = RNG.uniform(-30.0, 30.0, N)
ROLL = RNG.uniform(-30.0, 30.0, N)
LATITUDE = RNG.uniform(-80.0, 80.0, N)
ATTITUDE = (AZIMUTH, PITCH, ROLL, LATITUDE)


def azimuth_of(raw: RawMeans, latitude=LATITUDE, eta=0.0) -> np.ndarray:
    return solve(raw, latitude, eta, 0.0).azimuth_deg


def central_difference(plus: np.ndarray, minus: np.ndarray, step: float) -> np.ndarray:
    return azimuth_error_deg(plus, minus) / (2.0 * step)


def assert_relative(numeric: np.ndarray, analytic: np.ndarray) -> None:
    relative = np.abs(numeric - analytic) / np.abs(analytic)
    assert relative.max() < 1e-4


@pytest.mark.parametrize("axis", [0, 1])
def test_drift_sensitivity_eq_11_matches_a_finite_difference(axis):
    # A drift change d at position 1 leaves -d/2 in the half-difference (mu = eta = 0, so
    # the sensor frame at position 0 is the case frame): d = -2 step injects eps = +step.
    step = 1e-3
    name = ("drift_change_x_dph", "drift_change_y_dph")[axis]
    plus = sensor_means(*ATTITUDE, UnitParams(**{name: -2.0 * step}))
    minus = sensor_means(*ATTITUDE, UnitParams(**{name: 2.0 * step}))
    numeric = central_difference(azimuth_of(plus), azimuth_of(minus), step)
    assert_relative(numeric, drift_sensitivity(*ATTITUDE)[axis])


def test_latitude_sensitivity_eq_16_matches_a_finite_difference_with_the_icd_sign():
    step = 1e-3
    raw = sensor_means(*ATTITUDE, UnitParams())
    numeric = central_difference(
        azimuth_of(raw, LATITUDE + step), azimuth_of(raw, LATITUDE - step), step
    )
    assert_relative(numeric, latitude_sensitivity(AZIMUTH, PITCH, ROLL))


def test_index_error_sensitivity_matches_a_finite_difference():
    step = 1e-3
    plus = sensor_means(*ATTITUDE, UnitParams(eta_deg=step))
    minus = sensor_means(*ATTITUDE, UnitParams(eta_deg=-step))
    numeric = central_difference(azimuth_of(plus), azimuth_of(minus), step)
    assert_relative(numeric, index_error_sensitivity(PITCH, ROLL))


@pytest.mark.parametrize("axis", ["x", "y"])
def test_specific_force_sensitivity_matches_a_finite_difference(axis):
    # +step on position 0 and -step on position 1 moves the half-difference by +step.
    step = 1e-6
    raw = sensor_means(*ATTITUDE, UnitParams())
    first, second = f"a{axis}0", f"a{axis}1"

    def shifted(sign: float) -> RawMeans:
        return replace(
            raw,
            **{
                first: getattr(raw, first) + sign * step,
                second: getattr(raw, second) - sign * step,
            },
        )

    numeric = central_difference(azimuth_of(shifted(1.0)), azimuth_of(shifted(-1.0)), step)
    assert_relative(numeric, specific_force_sensitivity(*ATTITUDE)["xy".index(axis)])


def test_uncompensated_index_error_shifts_azimuth_by_half_eta_to_one_arcsecond():
    rng = np.random.default_rng(17)
    n = 20_000
    azimuth, latitude = rng.uniform(0.0, 360.0, n), rng.uniform(-80.0, 80.0, n)
    pitch, roll = rng.uniform(-15.0, 15.0, n), rng.uniform(-15.0, 15.0, n)
    # The first-order law's own error grows as eta^2: 0.5 arcsec at |eta| = 0.5 deg, about
    # 2 arcsec at SET_CAL's limit of 1 deg.
    eta, mu = rng.uniform(-0.5, 0.5, n), rng.uniform(-5.0, 5.0, n)
    raw = sensor_means(azimuth, pitch, roll, latitude, UnitParams(eta_deg=eta, mu_deg=mu))
    measured = solve(raw, latitude, 0.0, mu).azimuth_deg
    expected = eta / 2 * np.cos(np.deg2rad(roll)) / np.cos(np.deg2rad(pitch))
    assert np.max(np.abs(azimuth_error_deg(measured, azimuth) - expected)) * 3600.0 < 1.0


@pytest.mark.parametrize(("latitude", "printed_worst_deg"), [(20.0, 0.057), (60.0, 0.108)])
def test_papers_figure_3_worst_case_over_heading(latitude, printed_worst_deg):
    # Pitch = roll = 5 deg, eps_x = eps_y = 0.01 deg/h, every heading in 0.1 deg steps.
    heading = np.arange(0.0, 360.0, 0.1)
    raw = sensor_means(
        heading,
        5.0,
        5.0,
        latitude,
        UnitParams(drift_change_x_dph=-0.02, drift_change_y_dph=-0.02),
    )
    full_model = np.abs(azimuth_error_deg(azimuth_of(raw, latitude), heading)).max()
    budget = error_budget(
        heading,
        5.0,
        5.0,
        latitude,
        UnitSpec(residual_drift_x_dph=0.01, residual_drift_y_dph=0.01),
        total_sample_s=100.0,
    )
    assert round(full_model, 3) == printed_worst_deg
    assert round(np.abs(budget.mean_deg).max(), 3) == printed_worst_deg


def test_noise_floor_at_level_is_arw_over_earth_rate_cos_latitude_root_t():
    # 0.01 deg/sqrt(h) over T = 1 h gives each half-difference axis 0.01 deg/h.
    on_equator = noise_floor_deg(0.0, 0.01, 3600.0)
    assert on_equator == pytest.approx(np.rad2deg(0.01 / EARTH_RATE_DPH), rel=1e-12)
    assert noise_floor_deg(60.0, 0.01, 900.0) == pytest.approx(4.0 * on_equator, rel=1e-12)
    spec = UnitSpec(arw_dpsh=0.01)
    level = error_budget(np.arange(0.0, 360.0, 30.0), 0.0, 0.0, 60.0, spec, total_sample_s=900.0)
    assert np.allclose(level.sigma_deg, 4.0 * on_equator, rtol=1e-12)


def test_budget_terms_add_up_and_terms_in_sigma_adds_independent_terms_in_quadrature():
    spec = UnitSpec(
        residual_drift_x_dph=0.003,
        residual_drift_y_dph=-0.002,
        eta_residual_deg=0.02,
        latitude_error_deg=0.1,
        accel_bias_residual_g=1e-4,
        arw_dpsh=0.005,
    )
    budget = error_budget(*ATTITUDE, spec, total_sample_s=100.0)
    terms = (budget.drift_deg, budget.index_deg, budget.latitude_deg, budget.accel_deg)
    assert np.allclose(budget.mean_deg, sum(terms), rtol=0.0, atol=1e-13)
    assert np.array_equal(budget.sigma_deg, budget.noise_sigma_deg)
    # The variance of a sum of independent errors is the sum of their variances, and the x
    # and y residuals are independent: each enters with its own sensitivity squared.
    d_eps_x, d_eps_y = drift_sensitivity(*ATTITUDE)
    d_fx, d_fy = specific_force_sensitivity(*ATTITUDE)
    independent = (
        d_eps_x * 0.003,
        d_eps_y * -0.002,
        d_fx * 1e-4,
        d_fy * 1e-4,
        budget.index_deg,
        budget.latitude_deg,
    )
    bounded = error_budget(*ATTITUDE, spec, total_sample_s=100.0, terms_in_sigma=True)
    expected = np.sqrt(budget.noise_sigma_deg**2 + sum(t**2 for t in independent))
    assert np.allclose(bounded.sigma_deg, expected, rtol=1e-12)
    # Each term is its sensitivity times its residual, in the sign the finite differences found.
    index = index_error_sensitivity(PITCH, ROLL) * 0.02
    assert np.allclose(budget.index_deg, index, rtol=1e-12)


def test_monte_carlo_of_the_noisy_model_matches_the_predicted_mean_and_sigma():
    draws = 3_000
    attitudes = [(30.0, 0.0, 0.0, 45.0), (200.0, 12.0, -8.0, 60.0), (315.0, -15.0, 15.0, 20.0)]
    eta_true, latitude_error = 0.05, 0.1
    params = UnitParams(
        eta_deg=eta_true,
        drift_change_x_dph=0.006,
        drift_change_y_dph=-0.004,
        arw_dpsh=0.005,
        # Far noisier than a real accelerometer, so that both noise paths visibly count.
        accel_noise_g=3e-2,
        sample_s=50.0,
    )
    spec = UnitSpec(
        residual_drift_x_dph=-0.003,
        residual_drift_y_dph=0.002,
        eta_residual_deg=eta_true,
        latitude_error_deg=latitude_error,
        arw_dpsh=0.005,
    )
    rng = np.random.default_rng(2024)
    for azimuth, pitch, roll, latitude in attitudes:
        raw = forward_raw(np.full(draws, azimuth), pitch, roll, latitude, params, rng)
        measured = solve(raw, latitude + latitude_error, 0.0, 0.0).azimuth_deg
        errors = azimuth_error_deg(measured, azimuth)
        predicted = error_budget(
            azimuth, pitch, roll, latitude, spec, total_sample_s=100.0, accel_noise_g=3e-2
        )
        # 3,000 draws estimate a sigma to 1.3 % and a mean to 1.8 % of sigma (1-sigma each).
        assert np.std(errors) == pytest.approx(predicted.sigma_deg, rel=0.10)
        standard_error = predicted.sigma_deg / np.sqrt(draws)
        assert abs(np.mean(errors) - predicted.mean_deg) < 4.0 * standard_error


# The shipped acceptance plan's unit_spec (fixtures/plans/acceptance.toml) over 2 x 50 s, at
# the emulator station's latitude: the prediction every acceptance record carries.
ACCEPTANCE_SPEC = UnitSpec(
    residual_drift_x_dph=0.005,
    residual_drift_y_dph=0.005,
    eta_residual_deg=0.005,
    latitude_error_deg=0.01,
    accel_bias_residual_g=1e-4,
    arw_dpsh=0.001,
)
ACCEPTANCE_TOTAL_S = 100.0
STATION_LATITUDE = 31.2
HEADINGS_16 = np.arange(0.0, 360.0, 22.5)


def monte_carlo_azimuth_sigma(
    azimuth: float, pitch: float, roll: float, spec: UnitSpec, draws: int, rng
) -> float:
    """The azimuth error's standard deviation when every residual of `spec` is drawn as an
    independent normal of that 1-sigma, realised in the forward model and solved by part C.

    A drift (bias) change c at position 1 leaves -c/2 in the half-difference, so c = -2 eps;
    eta is the unit's true index error against a calibration of 0; the latitude error is
    the latitude the solve uses minus the true one; ARW is the forward model's own noise."""

    def drawn(size: float) -> np.ndarray:
        return size * rng.standard_normal(draws)

    params = UnitParams(
        eta_deg=drawn(spec.eta_residual_deg),
        drift_change_x_dph=-2.0 * drawn(spec.residual_drift_x_dph),
        drift_change_y_dph=-2.0 * drawn(spec.residual_drift_y_dph),
        accel_bias_change_x_g=-2.0 * drawn(spec.accel_bias_residual_g),
        accel_bias_change_y_g=-2.0 * drawn(spec.accel_bias_residual_g),
        arw_dpsh=spec.arw_dpsh,
        sample_s=ACCEPTANCE_TOTAL_S / 2.0,
    )
    raw = forward_raw(np.full(draws, azimuth), pitch, roll, STATION_LATITUDE, params, rng)
    used_latitude = STATION_LATITUDE + drawn(spec.latitude_error_deg)
    measured = solve(raw, used_latitude, 0.0, 0.0).azimuth_deg
    return float(np.std(azimuth_error_deg(measured, azimuth)))


@pytest.mark.parametrize(("pitch", "roll"), [(0.0, 0.0), (10.0, 0.0), (-5.0, 5.0)])
def test_predicted_sigma_matches_a_monte_carlo_of_the_forward_model_at_16_headings(pitch, roll):
    # A sample standard deviation of n normal draws has a relative standard error of
    # 1 / sqrt(2 (n - 1)): 0.79 % at 8,000 draws, so the 5 % tolerance is 6.3 of them.
    draws = 8_000
    standard_error = 1.0 / np.sqrt(2.0 * (draws - 1))
    assert 0.05 / standard_error > 6.0
    rng = np.random.default_rng(1313)
    simulated = np.array(
        [
            monte_carlo_azimuth_sigma(h, pitch, roll, ACCEPTANCE_SPEC, draws, rng)
            for h in HEADINGS_16
        ]
    )
    predicted = error_budget(
        HEADINGS_16,
        pitch,
        roll,
        STATION_LATITUDE,
        ACCEPTANCE_SPEC,
        total_sample_s=ACCEPTANCE_TOTAL_S,
        terms_in_sigma=True,
    ).sigma_deg
    assert np.all(np.abs(simulated / predicted - 1.0) < 0.05)
    if pitch == roll == 0.0:
        # At level, independent x and y residuals give a sigma that does not depend on heading
        # (eps sqrt(cos^2 + sin^2) / (We cos phi)): the 16 simulated sigmas spread by their
        # own sampling noise only.
        assert simulated.std() / simulated.mean() < 3.0 * standard_error
    # Summing the x and y terms before squaring (the old budget) swung the prediction between
    # 0.0268 and 0.0417 deg at level; this Monte Carlo tells it apart by far more than 5 %.
    d_eps_x, d_eps_y = drift_sensitivity(HEADINGS_16, pitch, roll, STATION_LATITUDE)
    d_fx, d_fy = specific_force_sensitivity(HEADINGS_16, pitch, roll, STATION_LATITUDE)
    budget = error_budget(
        HEADINGS_16,
        pitch,
        roll,
        STATION_LATITUDE,
        ACCEPTANCE_SPEC,
        total_sample_s=ACCEPTANCE_TOTAL_S,
    )
    summed_first = np.sqrt(
        budget.noise_sigma_deg**2
        + ((d_eps_x + d_eps_y) * 0.005) ** 2
        + (index_error_sensitivity(pitch, roll) * 0.005) ** 2
        + (latitude_sensitivity(HEADINGS_16, pitch, roll) * 0.01) ** 2
        + ((d_fx + d_fy) * 1e-4) ** 2
    )
    assert np.abs(simulated / summed_first - 1.0).max() > 0.15
