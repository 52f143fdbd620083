"""Reference model of the two-position DTG north finder: what it measures, what it computes.

Three jobs, all vectorised with numpy (every angle or parameter may be a scalar or an array;
they broadcast against each other):

- the forward model: the RAW means (ICD A.4) a unit at rest at a given attitude and latitude
  reports, noise-free (`sensor_means`) or with white noise (`forward_raw`);
- the inverse, ICD part C exactly (`solve`), in float64 for the bench or step by step in
  float32 as the unit's DSP computes it; the paper's misprinted eq. (9) is kept beside it
  (`solve_printed_eq9`) only so a test can show what is wrong with it;
- the error budget: the paper's sensitivities (eqs. (11), (16), the index error) and the
  noise floor, so the bench can print a predicted mean and 1-sigma beside each measured error.

Frames and signs (ICD A.4, derived here, not taken from the paper's figures):
- NED navigation frame; the case attitude is a 3-2-1 Euler sequence azimuth psi, pitch theta,
  roll gamma. C (NED to case) is the paper's eq. (2); only its rows 1 and 2 are used (its
  printed last element, cos theta sin gamma, should read cos theta cos gamma).
- Earth rate in NED is We (cos phi, 0, -sin phi); specific force at rest is (0, 0, -1) g, i.e.
  it points up. In the case frame: f = C (0, 0, -1) = (sin theta, -cos theta sin gamma, ...),
  so a level unit reads 0, 0 and nose up gives +sin(pitch), as A.4 says.
- The paper's eq. (4) works with gravity instead, a = C (0, 0, g) = -f. Both conventions
  appear below under explicit names: `specific_force_fx/fy` (what the unit reports) and
  `gravity_ax/ay` (the paper's, ax = -fx), because mixing them flips pitch and roll.
- The sensor cluster at index position k is the case frame turned about +z (down) by
  beta_k = mu + index_k, index_0 = 0, index_1 = pi + eta. A vector v given in the case frame
  has sensor components (cos beta vx + sin beta vy, -sin beta vx + cos beta vy).
- The half-difference of the two positions is then cos(eta/2) times the case vector turned by
  alpha = mu + eta/2, which is exactly what ICD part C step 2 undoes, and substituting the
  case-frame components into the paper's eq. (7) gives part C step 4 (both checked by the
  round-trip test). This forward model therefore needed no sign change to agree with part C.

Error sign convention throughout: an error is measured minus true (the drift residual is the
measured case-frame rate minus the true one, the latitude error is the latitude used minus
the true one, the index residual is the true eta minus the calibrated one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from bench.angles import difference_deg, heading_deg

EARTH_RATE_RAD_S = 7.2921150e-5
# The ICD's value in deg/h, used as written (part C: "not a rounded one").
EARTH_RATE_DPH = 15.0410668761
SECONDS_PER_HOUR = 3600.0

FloatArray = NDArray[np.floating[Any]]


@dataclass(frozen=True)
class UnitParams:
    """What the forward model needs to know about one unit. Any field may be an array.

    Drift and bias are constant in the sensor frame, so they cancel in the half-difference;
    the drift change is what the gyro's drift does between the two positions (it is added at
    position 1 only) and leaves a residual of -drift_change/2 in the half-difference. The
    accelerometer bias change does the same for the specific force.
    `sample_s` is the length of one position's mean, i.e. its number of 1 Hz samples.
    """

    eta_deg: ArrayLike = 0.0
    mu_deg: ArrayLike = 0.0
    drift_x_dph: ArrayLike = 0.0
    drift_y_dph: ArrayLike = 0.0
    drift_change_x_dph: ArrayLike = 0.0
    drift_change_y_dph: ArrayLike = 0.0
    accel_bias_x_g: ArrayLike = 0.0
    accel_bias_y_g: ArrayLike = 0.0
    accel_bias_change_x_g: ArrayLike = 0.0
    accel_bias_change_y_g: ArrayLike = 0.0
    arw_dpsh: ArrayLike = 0.0
    accel_noise_g: ArrayLike = 0.0
    sample_s: ArrayLike = 50.0


# Array-holding records compare by identity: a field-wise == of arrays has no single truth value.
@dataclass(frozen=True, eq=False)
class RawMeans:
    """The RAW means of both positions, in the sensor frame, as the unit reports them.

    `ax*`/`ay*` are the ICD's `ax_g`/`ay_g`: specific force (level reads 0, nose up reads
    +sin(pitch)), not the paper's gravity components.
    """

    gx0: FloatArray
    gy0: FloatArray
    ax0: FloatArray
    ay0: FloatArray
    gx1: FloatArray
    gy1: FloatArray
    ax1: FloatArray
    ay1: FloatArray

    @classmethod
    def from_positions(cls, position0: Any, position1: Any) -> RawMeans:
        """From two positions, each a (gx_dph, gy_dph, ax_g, ay_g) sequence or an object with
        those attributes (a RAW reply's position)."""
        p0, p1 = _position_values(position0), _position_values(position1)
        return cls(*p0, *p1)

    def positions(self) -> tuple[tuple[FloatArray, ...], tuple[FloatArray, ...]]:
        """((gx0, gy0, ax0, ay0), (gx1, gy1, ax1, ay1)), the RAW reply's order."""
        return (self.gx0, self.gy0, self.ax0, self.ay0), (self.gx1, self.gy1, self.ax1, self.ay1)


def _position_values(position: Any) -> tuple[FloatArray, ...]:
    if isinstance(position, Sequence):
        values = tuple(position)
    else:
        values = (position.gx_dph, position.gy_dph, position.ax_g, position.ay_g)
    if len(values) != 4:
        raise ValueError(f"a position has 4 values (gx, gy, ax, ay), not {len(values)}")
    return tuple(np.asarray(v, dtype=np.float64) for v in values)


@dataclass(frozen=True, eq=False)
class CaseFrame:
    """Horizontal components in the case frame: gyro rates (deg/h) and specific force (g)."""

    wx_dph: FloatArray
    wy_dph: FloatArray
    specific_force_fx_g: FloatArray
    specific_force_fy_g: FloatArray

    @property
    def gravity_ax_g(self) -> FloatArray:
        """The paper's ax (gravity, eq. (4)): -fx."""
        return -self.specific_force_fx_g

    @property
    def gravity_ay_g(self) -> FloatArray:
        """The paper's ay (gravity, eq. (4)): -fy."""
        return -self.specific_force_fy_g


@dataclass(frozen=True, eq=False)
class Attitude:
    """Azimuth in [0, 360), pitch and roll, all in degrees."""

    azimuth_deg: FloatArray
    pitch_deg: FloatArray
    roll_deg: FloatArray


# ---------------------------------------------------------------------------- forward model


def _radians(*angles_deg: ArrayLike) -> tuple[FloatArray, ...]:
    return tuple(np.deg2rad(np.asarray(a, dtype=np.float64)) for a in angles_deg)


def case_frame_at_rest(
    azimuth_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike, latitude_deg: ArrayLike
) -> CaseFrame:
    """The true case-frame x, y earth rate and specific force of a case at rest (eqs. (3), (4)
    with f = -a)."""
    psi, theta, gamma, phi = _radians(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
    north, down = EARTH_RATE_DPH * np.cos(phi), -EARTH_RATE_DPH * np.sin(phi)
    # Rows 1 and 2 of eq. (2) applied to the NED earth rate (north, 0, down).
    wx = np.cos(psi) * np.cos(theta) * north - np.sin(theta) * down
    row2_north = np.cos(psi) * np.sin(theta) * np.sin(gamma) - np.sin(psi) * np.cos(gamma)
    wy = row2_north * north + np.cos(theta) * np.sin(gamma) * down
    return CaseFrame(wx, wy, np.sin(theta), -np.cos(theta) * np.sin(gamma))


def _to_sensor(vx: FloatArray, vy: FloatArray, beta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Components in a frame turned by beta about +z of the vector (vx, vy)."""
    c, s = np.cos(beta), np.sin(beta)
    return c * vx + s * vy, -s * vx + c * vy


def sensor_means(
    azimuth_deg: ArrayLike,
    pitch_deg: ArrayLike,
    roll_deg: ArrayLike,
    latitude_deg: ArrayLike,
    params: UnitParams,
) -> RawMeans:
    """Noise-free RAW means at rest, drift and bias included."""
    case = case_frame_at_rest(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
    mu, eta = np.deg2rad(params.mu_deg), np.deg2rad(params.eta_deg)
    values = []
    for beta, change in ((mu, 0.0), (mu + np.pi + eta, 1.0)):
        gx, gy = _to_sensor(case.wx_dph, case.wy_dph, beta)
        ax, ay = _to_sensor(case.specific_force_fx_g, case.specific_force_fy_g, beta)
        values += [
            gx + params.drift_x_dph + change * np.asarray(params.drift_change_x_dph),
            gy + params.drift_y_dph + change * np.asarray(params.drift_change_y_dph),
            ax + params.accel_bias_x_g + change * np.asarray(params.accel_bias_change_x_g),
            ay + params.accel_bias_y_g + change * np.asarray(params.accel_bias_change_y_g),
        ]
    gx0, gy0, ax0, ay0, gx1, gy1, ax1, ay1 = np.broadcast_arrays(*values)
    return RawMeans(gx0, gy0, ax0, ay0, gx1, gy1, ax1, ay1)


def arw_sample_sigma_dph(arw_dpsh: ArrayLike) -> FloatArray:
    """1-sigma of one 1 Hz gyro sample: ARW (deg/sqrt(h)) * 60, because an ARW of A deg/sqrt(h)
    gives a mean over t hours a sigma of A / sqrt(t) deg/h, and 1 s is 1/3600 h."""
    return np.asarray(arw_dpsh) * np.sqrt(SECONDS_PER_HOUR)


def gyro_sample_sigma_dph(params: UnitParams) -> FloatArray:
    """1-sigma of one 1 Hz gyro sample of this unit (see `arw_sample_sigma_dph`)."""
    return arw_sample_sigma_dph(params.arw_dpsh)


def accel_sample_sigma_g(params: UnitParams) -> FloatArray:
    """1-sigma of one 1 Hz accelerometer sample."""
    return np.asarray(params.accel_noise_g, dtype=np.float64)


def gyro_mean_sigma_dph(params: UnitParams) -> FloatArray:
    """1-sigma of one position's gyro mean (sample_s independent 1 Hz samples)."""
    return gyro_sample_sigma_dph(params) / np.sqrt(params.sample_s)


def accel_mean_sigma_g(params: UnitParams) -> FloatArray:
    """1-sigma of one position's accelerometer mean."""
    return accel_sample_sigma_g(params) / np.sqrt(params.sample_s)


def forward_raw(
    azimuth_deg: ArrayLike,
    pitch_deg: ArrayLike,
    roll_deg: ArrayLike,
    latitude_deg: ArrayLike,
    params: UnitParams,
    rng: np.random.Generator,
) -> RawMeans:
    """RAW means with independent white noise on each of the eight means."""
    mean = sensor_means(azimuth_deg, pitch_deg, roll_deg, latitude_deg, params)
    gyro, accel = gyro_mean_sigma_dph(params), accel_mean_sigma_g(params)
    sigmas = (gyro, gyro, accel, accel, gyro, gyro, accel, accel)
    values = mean.positions()[0] + mean.positions()[1]
    noisy = [
        v + sigma * rng.standard_normal(v.shape) for v, sigma in zip(values, sigmas, strict=True)
    ]
    return RawMeans(*noisy)


# ---------------------------------------------------------------------------- ICD part C


def _float_type(dtype: DTypeLike) -> type[np.floating[Any]]:
    kind = np.dtype(dtype)
    if kind not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"solve computes in float32 or float64, not {kind}")
    return kind.type


def case_frame_from_raw(
    raw: RawMeans, eta_deg: ArrayLike, mu_deg: ArrayLike, dtype: DTypeLike = np.float64
) -> CaseFrame:
    """ICD part C steps 1 and 2: half-differences, then undo the index and mounting errors.

    Every operation runs in `dtype` (float32: as the unit's DSP does).
    """
    ft = _float_type(dtype)

    def half_difference(first: ArrayLike, second: ArrayLike) -> FloatArray:
        return (np.asarray(first, dtype=ft) - np.asarray(second, dtype=ft)) / ft(2)

    eta = np.deg2rad(np.asarray(eta_deg, dtype=ft))
    alpha = np.deg2rad(np.asarray(mu_deg, dtype=ft)) + eta / ft(2)
    c, s, scale = np.cos(alpha), np.sin(alpha), np.cos(eta / ft(2))

    def undo(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        return (x * c - y * s) / scale, (x * s + y * c) / scale

    wx, wy = undo(half_difference(raw.gx0, raw.gx1), half_difference(raw.gy0, raw.gy1))
    fx, fy = undo(half_difference(raw.ax0, raw.ax1), half_difference(raw.ay0, raw.ay1))
    return CaseFrame(wx, wy, fx, fy)


def azimuth_from_rad(psi_rad: FloatArray, ft: type[np.floating[Any]] = np.float64) -> FloatArray:
    """Radians to a heading in degrees, [0, 360); a value that rounds to 360 becomes 0 (ICD A.6)."""
    return np.asarray(heading_deg(np.rad2deg(psi_rad)), dtype=ft)


def _mended_eq9(
    wx: FloatArray, wy: FloatArray, ax: FloatArray, ay: FloatArray, vertical: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Numerator and denominator of part C step 4, psi = atan2(n, d); vertical = We sin(phi).

    Python number literals keep the inputs' dtype (NEP 50), so float32 stays float32."""
    one_minus_ax2 = 1 - ax * ax
    numerator = -(ax * ay * wx + one_minus_ax2 * wy + vertical * ay)
    return numerator, (wx + ax * vertical) * np.sqrt(one_minus_ax2 - ay * ay)


def solve_case_frame(
    case: CaseFrame, latitude_deg: ArrayLike, dtype: DTypeLike = np.float64
) -> Attitude:
    """ICD part C steps 3 to 5 on case-frame components: the mended eq. (9), pitch, roll."""
    ft = _float_type(dtype)
    wx, wy = np.asarray(case.wx_dph, dtype=ft), np.asarray(case.wy_dph, dtype=ft)
    ax, ay = np.asarray(case.gravity_ax_g, dtype=ft), np.asarray(case.gravity_ay_g, dtype=ft)
    vertical = ft(EARTH_RATE_DPH) * np.sin(np.deg2rad(np.asarray(latitude_deg, dtype=ft)))
    numerator, denominator = _mended_eq9(wx, wy, ax, ay, vertical)
    return Attitude(
        azimuth_deg=azimuth_from_rad(np.arctan2(numerator, denominator), ft),
        pitch_deg=np.rad2deg(np.arcsin(-ax)),
        roll_deg=np.rad2deg(np.arcsin(ay / np.sqrt(1 - ax * ax))),
    )


def solve(
    raw: RawMeans,
    latitude_deg: ArrayLike,
    eta_deg: ArrayLike,
    mu_deg: ArrayLike,
    dtype: DTypeLike = np.float64,
) -> Attitude:
    """ICD part C: azimuth in [0, 360), pitch and roll of the case, from the RAW means.

    With dtype=np.float32 every step is IEEE float32, standing in for the TMS320C32's own
    32-bit floating point: the unit's answer, not the bench's.
    """
    return solve_case_frame(case_frame_from_raw(raw, eta_deg, mu_deg, dtype), latitude_deg, dtype)


def solve_printed_eq9(
    raw: RawMeans, latitude_deg: ArrayLike, eta_deg: ArrayLike, mu_deg: ArrayLike
) -> FloatArray:
    """Azimuth (degrees, [0, 360)) by the paper's eq. (9) as printed, which is wrong.

    The print lacks the leading minus of the numerator and the factor ax of We sin(phi) in
    the denominator (ICD C.4). It is read here with a quadrant-correct atan2 of the printed
    numerator and denominator, so those two misprints are the only differences from `solve`.
    Kept only so a test documents the misprint; never use it for a result.
    """
    case = case_frame_from_raw(raw, eta_deg, mu_deg)
    wx, wy, ax, ay = case.wx_dph, case.wy_dph, case.gravity_ax_g, case.gravity_ay_g
    vertical = EARTH_RATE_DPH * np.sin(np.deg2rad(latitude_deg))
    numerator = ax * ay * wx + (1 - ax**2) * wy + vertical * ay
    denominator = (wx + vertical) * np.sqrt(1 - ax**2 - ay**2)
    return azimuth_from_rad(np.arctan2(numerator, denominator))


# ---------------------------------------------------------------------------- error budget


def azimuth_error_deg(measured_deg: ArrayLike, true_deg: ArrayLike) -> FloatArray:
    """Measured minus true azimuth, the short way round: (-180, 180] (bench.angles)."""
    difference = np.asarray(measured_deg) - np.asarray(true_deg)
    return difference_deg(difference.astype(np.float64))


def drift_sensitivity(
    azimuth_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike, latitude_deg: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """(d psi / d eps_x, d psi / d eps_y) in degrees of azimuth per deg/h, the paper's
    eq. (11) as ICD part C writes it. eps is the error of the case-frame half-difference
    rates wx, wy (measured minus true); a drift change d at position 1 gives eps = -d/2."""
    psi, theta, gamma, phi = _radians(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
    per_we = np.rad2deg(1.0) / (EARTH_RATE_DPH * np.cos(phi))
    d_eps_x = (np.tan(theta) * np.tan(gamma) * np.cos(psi) - np.sin(psi) / np.cos(theta)) * per_we
    d_eps_y = -np.cos(psi) / np.cos(gamma) * per_we
    return d_eps_x, d_eps_y


def latitude_sensitivity(
    azimuth_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike
) -> FloatArray:
    """d psi / d phi (degrees per degree of latitude error, used minus true): eq. (16)."""
    psi, theta, gamma = _radians(azimuth_deg, pitch_deg, roll_deg)
    return np.tan(theta) * np.sin(psi) - np.tan(gamma) * np.cos(psi) / np.cos(theta)


def index_error_sensitivity(pitch_deg: ArrayLike, roll_deg: ArrayLike) -> FloatArray:
    """d psi / d eta (degrees per degree of uncompensated index error, true eta minus the
    calibrated one): cos(roll) / (2 cos(pitch)), ICD part C. The half-difference of an
    over-rotated pair is the case vector turned by eta/2 about the case's z axis, and a turn
    about body z moves the 3-2-1 azimuth by cos(roll) / cos(pitch) times as much."""
    theta, gamma = _radians(pitch_deg, roll_deg)
    return np.cos(gamma) / (2.0 * np.cos(theta))


def specific_force_sensitivity(
    azimuth_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike, latitude_deg: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """(d psi / d fx, d psi / d fy) in degrees of azimuth per g of error in the case-frame
    specific-force half-differences (the unit's convention, measured minus true).

    Derived analytically: the chain rule through part C's mended eq. (9), evaluated at the
    true case-frame values (the paper omits this term as negligible for 1e-4 g sensors).
    """
    case = case_frame_at_rest(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
    wx, wy, ax, ay = case.wx_dph, case.wy_dph, case.gravity_ax_g, case.gravity_ay_g
    vertical = EARTH_RATE_DPH * np.sin(np.deg2rad(np.asarray(latitude_deg, dtype=np.float64)))
    numerator, denominator = _mended_eq9(wx, wy, ax, ay, vertical)
    level, horizontal = np.sqrt(1 - ax**2 - ay**2), wx + ax * vertical
    d_num = (-(ay * wx - 2 * ax * wy), -(ax * wx + vertical))
    d_den = (vertical * level - horizontal * ax / level, -horizontal * ay / level)
    norm = numerator**2 + denominator**2
    # psi = atan2(n, d): d psi = (d dn - n dd) / (n^2 + d^2); f = -a flips the sign.
    d_fx, d_fy = (
        -np.rad2deg((denominator * dn - numerator * dd) / norm)
        for dn, dd in zip(d_num, d_den, strict=True)
    )
    return d_fx, d_fy


def _half_difference_sigma(sample_sigma: ArrayLike, total_sample_s: ArrayLike) -> FloatArray:
    """1-sigma of a half-difference (x0 - x1) / 2 of two means of T/2 one-hertz samples each:
    sqrt(2) * (sigma / sqrt(T/2)) / 2 = sigma / sqrt(T)."""
    return np.asarray(sample_sigma) / np.sqrt(total_sample_s)


def noise_floor_deg(
    latitude_deg: ArrayLike, arw_dpsh: ArrayLike, total_sample_s: ArrayLike
) -> FloatArray:
    """Azimuth 1-sigma from gyro angle random walk at level: ARW / (We cos(phi) sqrt(T)).

    ARW in deg/sqrt(h) and T (both positions together) in seconds: each half-difference rate
    then has a sigma of ARW * 60 / sqrt(T) deg/h (two means of T/2 each, halved), and a
    level unit turns it into azimuth through 1 / (We cos(phi)) radians per unit rate.
    """
    rate_sigma = _half_difference_sigma(arw_sample_sigma_dph(arw_dpsh), total_sample_s)
    return np.rad2deg(rate_sigma / (EARTH_RATE_DPH * np.cos(np.deg2rad(latitude_deg))))


@dataclass(frozen=True)
class UnitSpec:
    """The errors a unit type is specified to: residuals (measured minus true) and noise.

    This is the plan's `[unit_spec]` itself (bench.config.plan validates the section into it,
    its keys are these names, its defaults the plan's nominal spec). A plan states each
    residual as the 1-sigma size of an error of unknown sign; the error budget also takes
    them signed, as one unit's residuals. Nothing stated: 0.

    residual_drift_x/y_dph are the case-frame drift residuals that do not cancel (e.g.
    -drift_change/2); accel_bias_residual_g is a residual specific-force error of the
    case-frame half-differences, taken on both axes with the same sign for the mean and as two
    independent errors of that size for the sigma. The slow noise (the last three) is not in
    the budget: the calibration carries it (bench.calibration_noise).
    """

    residual_drift_x_dph: float = 0.0
    residual_drift_y_dph: float = 0.0
    eta_residual_deg: float = 0.0
    latitude_error_deg: float = 0.0
    accel_bias_residual_g: float = 0.0
    arw_dpsh: float = 0.0
    """Angle random walk of each gyro, deg/sqrt(h)."""
    bias_instability_dph: float = 0.0
    """Bias instability of each gyro, deg/h."""
    rrw_dphph: float = 0.0
    """Rate random walk of each gyro, deg/h/sqrt(h)."""
    accel_bias_instability_g: float = 0.0
    """Bias instability of each accelerometer, g."""


@dataclass(frozen=True, eq=False)
class Budget:
    """Azimuth error budget in degrees: signed contributions, their sum and the 1-sigma.

    The drift and accelerometer terms come from two independent residuals each (x and y);
    their parts are kept apart because, as errors of unknown sign, they add in quadrature.
    """

    drift_x_deg: FloatArray
    drift_y_deg: FloatArray
    index_deg: FloatArray
    latitude_deg: FloatArray
    accel_x_deg: FloatArray
    accel_y_deg: FloatArray
    mean_deg: FloatArray
    noise_sigma_deg: FloatArray
    sigma_deg: FloatArray

    @property
    def drift_deg(self) -> FloatArray:
        """The signed drift contribution, eq. (11): both parts together."""
        return self.drift_x_deg + self.drift_y_deg

    @property
    def accel_deg(self) -> FloatArray:
        """The signed accelerometer contribution: both parts together."""
        return self.accel_x_deg + self.accel_y_deg

    @property
    def drift_sigma_deg(self) -> FloatArray:
        """The drift's share of the sigma when its residuals are independent and of unknown
        sign: the root sum of squares of the x and y parts."""
        return np.hypot(self.drift_x_deg, self.drift_y_deg)

    @property
    def accel_sigma_deg(self) -> FloatArray:
        """The accelerometer's share of the sigma, as `drift_sigma_deg`."""
        return np.hypot(self.accel_x_deg, self.accel_y_deg)


def error_budget(
    azimuth_deg: ArrayLike,
    pitch_deg: ArrayLike,
    roll_deg: ArrayLike,
    latitude_deg: ArrayLike,
    spec: UnitSpec,
    *,
    total_sample_s: ArrayLike,
    accel_noise_g: ArrayLike = 0.0,
    terms_in_sigma: bool = False,
) -> Budget:
    """Predicted azimuth error (measured minus true) of a unit at this attitude and latitude,
    measured over `total_sample_s` (both positions together); accel_noise_g is the 1-sigma
    of one 1 Hz accelerometer sample (0: ignored; a plan does not state it).

    mean_deg is the sum of the deterministic terms (first order, wrapped to (-180, 180]).
    noise_sigma_deg propagates the white noise of the half-differences (gyro ARW and, if
    given, accelerometer noise) through the sensitivities at this attitude; at level it is
    `noise_floor_deg`. sigma_deg is noise_sigma_deg, or with terms_in_sigma=True the RSS of
    it and every deterministic term, for a spec whose residuals are 1-sigma sizes of
    independent errors of unknown sign. Independent means each residual on its own axis:
    the x and y drift parts (and the two accelerometer parts) enter the RSS separately. Their
    sum would be right only for residuals equal and of one sign, and would make the sigma
    swing with heading (at level by sqrt(1 +- sin(2 psi))) where the errors do not.
    """
    d_eps_x, d_eps_y = drift_sensitivity(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
    d_fx, d_fy = specific_force_sensitivity(azimuth_deg, pitch_deg, roll_deg, latitude_deg)
    terms = np.broadcast_arrays(
        d_eps_x * spec.residual_drift_x_dph,
        d_eps_y * spec.residual_drift_y_dph,
        index_error_sensitivity(pitch_deg, roll_deg) * spec.eta_residual_deg,
        latitude_sensitivity(azimuth_deg, pitch_deg, roll_deg) * spec.latitude_error_deg,
        d_fx * spec.accel_bias_residual_g,
        d_fy * spec.accel_bias_residual_g,
    )
    rate_sigma = _half_difference_sigma(arw_sample_sigma_dph(spec.arw_dpsh), total_sample_s)
    force_sigma = _half_difference_sigma(accel_noise_g, total_sample_s)
    noise = np.hypot(rate_sigma * np.hypot(d_eps_x, d_eps_y), force_sigma * np.hypot(d_fx, d_fy))
    sigma = np.sqrt(noise**2 + sum(t**2 for t in terms)) if terms_in_sigma else noise
    drift_x, drift_y, index, latitude, accel_x, accel_y = terms
    return Budget(
        drift_x_deg=drift_x,
        drift_y_deg=drift_y,
        index_deg=index,
        latitude_deg=latitude,
        accel_x_deg=accel_x,
        accel_y_deg=accel_y,
        mean_deg=difference_deg(sum(terms)),
        noise_sigma_deg=np.broadcast_to(noise, drift_x.shape),
        sigma_deg=np.broadcast_to(sigma, drift_x.shape),
    )
