"""Estimate the index error eta and the mounting error mu from two-position RAW data.

Pure arithmetic on RAW means taken at known case attitudes (the rate table's truth); no I/O.

Model and sign convention (ICD A.4, the same as `bench.model`):
the sensor frame at position k is the case frame turned about +z (down) by beta_k = mu + index_k,
with index_0 = 0 and index_1 = pi + eta (eta > 0: the indexer over-rotates). A case-frame
vector v has sensor components R(beta) v, where R(b) = [[cos b, sin b], [-sin b, cos b]] (a
frame rotation). With u = R(mu) v, the vector position 0 sees, position 1 sees
R(pi + eta) u = -R(eta) u, that is x1 = -(u_x cos eta + u_y sin eta), y1 = -(u_y cos eta -
u_x sin eta), plus the same constant drift or bias b at both positions. Then:

- half-difference d = (x0 - x1) / 2 = cos(eta/2) R(eta/2) u = cos(eta/2) R(alpha) v, with
  alpha = mu + eta/2 (what ICD part C step 2 undoes); b cancels;
- half-sum s = (x0 + x1) / 2 = b + sin(eta/2) [[sin(eta/2), -cos(eta/2)], [cos(eta/2),
  sin(eta/2)]] u, which in terms of d is *exactly* s = b + tan(eta/2) (-d_y, d_x).
  To first order this is the issue's s = b + (eta/2) (-u_y, u_x).

Because the relation in d is exact, the half-sum fit has no linearisation bias at any eta: no
iteration with the exact model is needed. The only approximation is that the regressor d is
itself noisy (errors in variables); its effect on eta is of relative order (sigma_d / |d|)^2,
about 1e-6 here. A drift change between the positions that is the same at every orientation
is absorbed as well: the reported drift is then drift + drift_change/2 (to first order).

Estimators:
- eta, the gyro drifts and the accelerometer biases: weighted least squares of the 4 half-sum
  equations per orientation (gx, gy, ax, ay) in t = tan(eta/2) and the four offsets, weights
  1/sigma^2 of each half-sum (sigma of a position mean / sqrt(2): both positions are assumed
  to have the same noise). The accelerometers of tilted orientations carry almost all the
  information: level, their d is zero and only the gyros (through the turning earth rate)
  separate eta from drift, a hundred times more weakly.
- alpha: weighted mean of the angles from each expected case-frame vector v (earth rate and
  specific force, from the truth attitude and latitude) to its measured half-difference d,
  weight |v|^2 / sigma_d^2 (the inverse variance of that angle); mu = alpha - eta/2.

Uncertainties: every estimate is a function of the 8 RAW means per orientation; its first-order
derivative with respect to them is propagated with the per-channel noise (a sandwich
covariance), which also gives the covariance of eta and alpha. The noise sigmas are the
caller's (the noise model of the unit). They are only scaled when the residuals refute them:
when a chi-square test rejects at NOISE_TEST_LEVEL, a sensor group's (gyro, accelerometer)
sigma is multiplied by its Birge ratio sqrt(chi2 / dof) of the half-sum residuals, and
alpha's once more by the ratio of its own angle residuals (which alone reveal errors of the
truth attitude). Never scaled down, and not for the ordinary scatter of chi2 either (a plain
max(1, Birge) would report more than the bound for a third of perfectly modelled units).
The Cramer-Rao bounds are computed independently of the estimators, from
the Fisher information of the full RAW model (eta, mu, two drifts, two biases) with the
caller's sigmas, so a test can compare the estimator's scatter with them. The result also
gives the residuals' total chi-square with the caller's sigmas (half-sums and angles) and its
degrees of freedom, 4 per orientation less 5 plus one per angle less 1, for the caller to judge.

Refusal: eta is only reported when at least two orientations are tilted by MIN_TILT_DEG or
more in case-frame tilt directions at least MIN_TILT_SEPARATION_DEG apart, and its Cramer-Rao
bound is at most `max_eta_sigma_deg`. Otherwise the result says why, eta and mu are None, and
alpha = mu + eta/2 is still given (and mu, if the caller knows eta from elsewhere).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.angles import difference_deg
from bench.distributions import chi2_ppf
from bench.model import (
    RawMeans,
    UnitParams,
    accel_mean_sigma_g,
    case_frame_at_rest,
    gyro_mean_sigma_dph,
    sensor_means,
)
from protocol.messages import SENSOR_CHANNELS

FloatArray = NDArray[np.float64]

# A tilt far above the table's and the mounting's levelling errors (tenths of a degree), so the
# accelerometers' horizontal specific force is a signal and not a levelling residue.
MIN_TILT_DEG = 3.0
# Two tilts in nearly the same direction see nearly the same specific force: the change of the
# half-sum with the regressor, which is what separates eta from the bias, would be tiny.
MIN_TILT_SEPARATION_DEG = 30.0
# An uncompensated index error moves the azimuth by eta/2 (ICD part C): 0.01 deg of eta
# uncertainty costs 0.005 deg, a tenth of a typical noise floor (0.05 deg at ARW 0.002).
MAX_ETA_SIGMA_DEG = 0.01
# |normalized residual| above this flags an orientation (4 sigma: 6e-5 per channel by chance).
OUTLIER_LIMIT = 4.0
# Residuals refute the caller's noise model when chi2 exceeds its quantile at this level.
NOISE_TEST_LEVEL = 0.99
# Condition number of a column-scaled design beyond which its parameters are not separable.
_SINGULAR_CONDITION = 1e8

_SENSORS = ("gyro", "accel")
# J turns (x, y) into (-y, x): the half-sum regressor is tan(eta/2) J d.
_J = np.array([[0.0, -1.0], [1.0, 0.0]])


class GeometryError(ValueError):
    """Nothing at all can be estimated from these observations (not even alpha)."""


@dataclass(frozen=True)
class ChannelSigmas:
    """1-sigma of one position's mean, per RAW channel, the same at both positions."""

    gx_dph: float
    gy_dph: float
    ax_g: float
    ay_g: float

    @classmethod
    def from_unit_params(cls, params: UnitParams) -> ChannelSigmas:
        """From a unit's ARW, accelerometer noise and sample time (scalars)."""
        gyro, accel = float(gyro_mean_sigma_dph(params)), float(accel_mean_sigma_g(params))
        return cls(gyro, gyro, accel, accel)


@dataclass(frozen=True)
class CalibrationObservation:
    """One two-position measurement at a known case attitude (the truth, not the unit's)."""

    raw: RawMeans
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float
    latitude_deg: float
    sigma: ChannelSigmas


@dataclass(frozen=True)
class EtaPrior:
    """An index error known from elsewhere (an earlier tilted calibration), used for mu only
    when this geometry cannot separate eta."""

    eta_deg: float
    sigma_deg: float


@dataclass(frozen=True)
class Estimate:
    value: float
    sigma: float

    def as_dict(self, name: str, unit: str) -> dict[str, float]:
        return {f"{name}_{unit}": self.value, f"{name}_sigma_{unit}": self.sigma}


@dataclass(frozen=True)
class OrientationResidual:
    """Residuals of one orientation. Half-sum residuals are measured minus fitted, in the
    channel's unit, and normalized by the caller's sigma; angle residuals are the angle from
    the expected to the measured half-difference minus alpha (None where the vector is zero,
    e.g. the accelerometers at level)."""

    index: int
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float
    tilt_deg: float
    tilt_direction_deg: float
    half_sum: dict[str, float] | None
    half_sum_normalized: dict[str, float] | None
    angle_deg: dict[str, float | None]
    angle_normalized: dict[str, float | None]
    outlier: bool

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class CalibrationResult:
    """Estimates with 1-sigma (None where this geometry cannot give them), the bounds, the
    residuals and the verdict on eta."""

    eta_deg: Estimate | None
    mu_deg: Estimate | None
    alpha_deg: Estimate
    eta_mu_covariance_deg2: float | None
    eta_crlb_deg: float | None
    mu_crlb_deg: float | None
    drift_x_dph: Estimate | None
    drift_y_dph: Estimate | None
    accel_bias_x_g: Estimate | None
    accel_bias_y_g: Estimate | None
    eta_separable: bool
    mu_source: str | None
    message: str
    n_orientations: int
    n_tilted: int
    max_tilt_deg: float
    sigma_scale: dict[str, float]
    residual_chi2: float
    residual_dof: int
    residuals: tuple[OrientationResidual, ...]

    @property
    def outliers(self) -> tuple[int, ...]:
        """Indices of the orientations with a residual beyond OUTLIER_LIMIT."""
        return tuple(r.index for r in self.residuals if r.outlier)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: None for what was not estimated (never NaN)."""
        out: dict[str, Any] = {}
        for name, unit in (
            ("eta", "deg"),
            ("mu", "deg"),
            ("alpha", "deg"),
            ("drift_x", "dph"),
            ("drift_y", "dph"),
            ("accel_bias_x", "g"),
            ("accel_bias_y", "g"),
        ):
            estimate: Estimate | None = getattr(self, f"{name}_{unit}")
            if estimate is None:
                out |= {f"{name}_{unit}": None, f"{name}_sigma_{unit}": None}
            else:
                out |= estimate.as_dict(name, unit)
        out |= {
            "eta_mu_covariance_deg2": self.eta_mu_covariance_deg2,
            "eta_crlb_deg": self.eta_crlb_deg,
            "mu_crlb_deg": self.mu_crlb_deg,
            "eta_separable": self.eta_separable,
            "mu_source": self.mu_source,
            "message": self.message,
            "n_orientations": self.n_orientations,
            "n_tilted": self.n_tilted,
            "max_tilt_deg": self.max_tilt_deg,
            "sigma_scale": dict(self.sigma_scale),
            "residual_chi2": self.residual_chi2,
            "residual_dof": self.residual_dof,
            "outliers": list(self.outliers),
            "orientations": [r.as_dict() for r in self.residuals],
        }
        return out


def tilted_plan(
    n_tilted: int, tilt_deg: float, n_level: int = 4
) -> list[tuple[float, float, float]]:
    """Case attitudes (azimuth, pitch, roll) for a calibration: `n_tilted` orientations tilted
    by exactly `tilt_deg`, their tilt directions in the case frame evenly round the circle
    (and their azimuths too, so the gyros see the earth rate turn), then `n_level` level
    headings. The tilt direction is that of the case-frame horizontal specific force
    (sin(pitch), -cos(pitch) sin(roll)), so pitch = asin(sin(tilt) cos(dir)) and
    roll = asin(-sin(tilt) sin(dir) / cos(pitch))."""
    plan = []
    sin_tilt = math.sin(math.radians(tilt_deg))
    for k in range(n_tilted):
        direction = 2.0 * math.pi * k / n_tilted
        pitch = math.asin(sin_tilt * math.cos(direction))
        roll = math.asin(-sin_tilt * math.sin(direction) / math.cos(pitch))
        plan.append((360.0 * k / n_tilted, math.degrees(pitch), math.degrees(roll)))
    plan += [(360.0 * k / n_level, 0.0, 0.0) for k in range(n_level)]
    return plan


# ---------------------------------------------------------------------------- data


@dataclass(frozen=True)
class _Stacked:
    """The observations as arrays indexed [orientation, sensor (gyro, accel), axis (x, y)]."""

    x0: FloatArray
    x1: FloatArray
    sigma: FloatArray  # of one position's mean
    expected: FloatArray  # case-frame horizontal earth rate and specific force (truth)
    attitude: FloatArray  # [orientation, (azimuth, pitch, roll, latitude)]

    @property
    def half_sum(self) -> FloatArray:
        return (self.x0 + self.x1) / 2.0

    @property
    def half_difference(self) -> FloatArray:
        return (self.x0 - self.x1) / 2.0

    @property
    def half_sigma(self) -> FloatArray:
        """Sigma of a half-sum or half-difference: (x0 +- x1) / 2 of two equal-noise means."""
        return self.sigma / math.sqrt(2.0)


def _stack(observations: Sequence[CalibrationObservation]) -> _Stacked:
    if not observations:
        raise GeometryError("no observations: nothing to calibrate from")
    raw, sigma, attitude = [], [], []
    for i, obs in enumerate(observations):
        values = [float(v) for position in obs.raw.positions() for v in position]
        angles = [obs.azimuth_deg, obs.pitch_deg, obs.roll_deg, obs.latitude_deg]
        noise = [obs.sigma.gx_dph, obs.sigma.gy_dph, obs.sigma.ax_g, obs.sigma.ay_g]
        if not all(math.isfinite(v) for v in values + angles):
            raise ValueError(f"observation {i}: RAW means and attitude must be finite")
        if not all(math.isfinite(s) and s > 0 for s in noise):
            raise ValueError(f"observation {i}: every channel sigma must be finite and > 0")
        raw.append(values)
        sigma.append(noise)
        attitude.append(angles)
    raw_array = np.array(raw).reshape(-1, 2, 2, 2)  # [orientation, position, sensor, axis]
    attitude_array = np.array(attitude)
    case = case_frame_at_rest(*attitude_array.T)
    expected = np.stack(
        [
            np.stack([case.wx_dph, case.wy_dph], -1),
            np.stack([case.specific_force_fx_g, case.specific_force_fy_g], -1),
        ],
        1,
    )
    return _Stacked(
        x0=raw_array[:, 0],
        x1=raw_array[:, 1],
        sigma=np.array(sigma).reshape(-1, 2, 2),
        expected=expected,
        attitude=attitude_array,
    )


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


# ---------------------------------------------------------------------------- fits


def _noise_scale(chi2: float, dof: float) -> float:
    """The Birge ratio sqrt(chi2 / dof) if a chi-square test refutes the noise model, else 1."""
    if dof < 1.0 or chi2 <= chi2_ppf(NOISE_TEST_LEVEL, dof):
        return 1.0
    return math.sqrt(chi2 / dof)


@dataclass(frozen=True)
class _HalfSumFit:
    theta: FloatArray  # t = tan(eta/2), drift x, drift y, bias x, bias y
    residual: FloatArray  # [orientation, sensor, axis]
    normalized: FloatArray
    group_scale: FloatArray  # per sensor, see _noise_scale
    chi2: float  # of all the normalized residuals
    dof: int  # 4 per orientation less the 5 parameters (the leverages' sum)
    jacobian: FloatArray  # d theta / d (x0, x1): [parameter, position, orientation, sensor, axis]


@dataclass(frozen=True)
class _ScaledNormal:
    """A weighted design with unit-norm columns and the inverse of its normal matrix.

    Scaling the columns first makes the condition number a test of separability alone,
    not of the parameters' units (tan(eta/2) against deg/h against g).
    """

    columns: FloatArray  # weighted design / scale
    scale: FloatArray  # each column's norm
    inverse: FloatArray  # (columns^T columns)^-1

    @classmethod
    def of(cls, weighted: FloatArray) -> _ScaledNormal | None:
        """None when the columns are not separable (condition beyond _SINGULAR_CONDITION)."""
        scale = np.linalg.norm(weighted, axis=0)
        columns = weighted / scale
        if np.linalg.cond(columns) > _SINGULAR_CONDITION:
            return None
        return cls(columns, scale, np.linalg.inv(columns.T @ columns))


def _fit_half_sums(data: _Stacked) -> _HalfSumFit | None:
    """WLS of s = b + t J d; None when the design is singular (too few or identical tilts)."""
    n = data.x0.shape[0]
    design = np.zeros((n, 2, 2, 5))
    design[..., 0] = data.half_difference @ _J.T
    for column, (sensor, axis) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1)), start=1):
        design[:, sensor, axis, column] = 1.0
    a = design.reshape(-1, 5)
    sd = data.half_sigma.reshape(-1)
    if a.shape[0] < 5:
        return None
    scaled = _ScaledNormal.of(a / sd[:, None])
    if scaled is None:
        return None
    # theta = solver @ s
    solver = (scaled.inverse @ scaled.columns.T / sd) / scaled.scale[:, None]
    theta = solver @ data.half_sum.reshape(-1)
    residual = data.half_sum.reshape(-1) - a @ theta
    leverage = np.einsum("ij,ji->i", a, solver).reshape(n, 2, 2)
    normalized = (residual / sd).reshape(n, 2, 2)
    chi2 = (normalized**2).sum(axis=(0, 2))
    dof = 2 * n - leverage.sum(axis=(0, 2))
    # The estimate is solver @ (s - t J d) to first order in the noise (d is the regressor):
    # s and d are (x0 + x1)/2 and (x0 - x1)/2, hence these two blocks.
    t = theta[0]
    per_channel = solver.reshape(5, n, 2, 2)
    jacobian = np.stack(
        [
            np.einsum("qkpc,cd->qkpd", per_channel, (np.eye(2) - t * _J) / 2.0),
            np.einsum("qkpc,cd->qkpd", per_channel, (np.eye(2) + t * _J) / 2.0),
        ],
        1,
    )
    return _HalfSumFit(
        theta=theta,
        residual=residual.reshape(n, 2, 2),
        normalized=normalized,
        group_scale=np.array([_noise_scale(c, f) for c, f in zip(chi2, dof, strict=True)]),
        chi2=float(chi2.sum()),
        dof=round(float(dof.sum())),
        jacobian=jacobian,
    )


@dataclass(frozen=True)
class _AlphaFit:
    alpha: float  # radians
    angles: FloatArray  # [orientation, sensor], radians, from expected to measured
    weights: FloatArray  # inverse variances with the caller's sigmas (0: vector is zero)
    jacobian: FloatArray  # d alpha / d (x0, x1): [position, orientation, sensor, axis]

    @property
    def deviation(self) -> FloatArray:
        """Each angle minus alpha, wrapped to [-pi, pi)."""
        return (self.angles - self.alpha + math.pi) % (2.0 * math.pi) - math.pi

    @property
    def chi2(self) -> float:
        """The angles' chi-square about alpha, with the caller's sigmas."""
        return float((self.weights * self.deviation**2).sum())

    @property
    def dof(self) -> int:
        """One per angle that has a vector (weight > 0), less alpha."""
        return int((self.weights > 0).sum()) - 1


def _fit_alpha(data: _Stacked) -> _AlphaFit:
    """Weighted mean angle between each expected case vector v and its half-difference d.

    d = cos(eta/2) R(alpha) v turns v by -alpha, so the angle from d to v is alpha. The angle's
    derivative with respect to d is (d_y, -d_x) / |d|^2, taken at d = v (the turn by alpha,
    under a degree, does not change it at first order).
    """
    v, d = data.expected, data.half_difference
    norm2 = (v**2).sum(-1)
    gradient = np.stack([v[..., 1], -v[..., 0]], -1) / np.where(norm2 > 0, norm2, 1.0)[..., None]
    variance = (gradient**2 * data.half_sigma**2).sum(-1)
    weights = np.where(variance > 0, 1.0 / np.where(variance > 0, variance, 1.0), 0.0)
    total = weights.sum()
    # Below 1 rad^-2 alpha's sigma would exceed a radian: there is no horizontal vector at all
    # (at a pole at level), not a weak estimate.
    if total < 1.0:
        raise GeometryError(
            "no horizontal earth rate or specific force at any orientation: alpha cannot be "
            "estimated"
        )
    angles = np.arctan2(_cross(d, v), (d * v).sum(-1))
    alpha = float((weights * angles).sum() / total)
    share = (weights / total)[..., None] * gradient
    return _AlphaFit(alpha, angles, weights, np.stack([share / 2.0, -share / 2.0]))


def _crlb(data: _Stacked, eta_rad: float, mu_rad: float) -> tuple[float | None, float | None]:
    """Cramer-Rao bounds (degrees) of eta and mu: the inverse Fisher information of the full
    RAW model x_k = R(beta_k) v + b, beta_0 = mu, beta_1 = mu + pi + eta, unknowns (eta, mu,
    two drifts, two biases), with the caller's sigmas. d(R(beta) v)/d beta = (y, -x)."""
    means = sensor_means(
        *data.attitude.T, UnitParams(eta_deg=math.degrees(eta_rad), mu_deg=math.degrees(mu_rad))
    )
    n = data.x0.shape[0]
    jac = np.zeros((2, n, 2, 2, 6))
    for position, values in enumerate(means.positions()):
        vec = np.stack(values, -1).reshape(n, 2, 2)
        turn = np.stack([vec[..., 1], -vec[..., 0]], -1)
        jac[position, ..., 0] = turn if position == 1 else 0.0
        jac[position, ..., 1] = turn
        for column, (sensor, axis) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1)), start=2):
            jac[position, :, sensor, axis, column] = 1.0
    weighted = jac.reshape(-1, 6) / np.broadcast_to(data.sigma, (2, n, 2, 2)).reshape(-1, 1)
    scaled = _ScaledNormal.of(weighted)
    if scaled is None:
        return None, None
    variances = np.diag(scaled.inverse)[:2] / scaled.scale[:2] ** 2
    return math.degrees(math.sqrt(variances[0])), math.degrees(math.sqrt(variances[1]))


# ---------------------------------------------------------------------------- geometry


def _tilts(data: _Stacked) -> tuple[FloatArray, FloatArray]:
    """Tilt (deg) and tilt direction in the case frame (deg) of each orientation."""
    force = data.expected[:, 1]
    tilt = np.degrees(np.arcsin(np.clip(np.hypot(force[:, 0], force[:, 1]), 0.0, 1.0)))
    return tilt, np.degrees(np.arctan2(force[:, 1], force[:, 0]))


def _tilt_rule_met(tilt: FloatArray, direction: FloatArray) -> bool:
    """At least two tilts >= MIN_TILT_DEG whose directions differ by the minimum separation."""
    tilted = direction[tilt >= MIN_TILT_DEG]
    gaps = np.abs(difference_deg(tilted[:, None] - tilted[None, :]))
    return bool((gaps >= MIN_TILT_SEPARATION_DEG).any())


def _refusal(
    n: int,
    singular: bool,
    n_tilted: int,
    tilt_rule: bool,
    eta_crlb: float | None,
    max_eta_sigma_deg: float,
) -> str | None:
    """Why eta cannot be reported, or None; `singular`: the half-sum fit found no solution."""
    if n < 2:
        return (
            "eta not separable: a single orientation gives 4 half-sum equations for 5 unknowns "
            "(eta, two drifts, two biases)"
        )
    if singular:
        return "eta not separable: the half-sum equations are singular for this geometry"
    if not tilt_rule:
        return (
            f"eta not separable: it needs at least 2 orientations tilted >= {MIN_TILT_DEG:g} deg "
            f"in case-frame directions >= {MIN_TILT_SEPARATION_DEG:g} deg apart, this plan has "
            f"{n_tilted} tilted; without them the accelerometers cannot tell eta from their bias "
            "and the gyros alone bound eta only to "
            + ("nothing" if eta_crlb is None else f"{eta_crlb:.3g} deg")
        )
    if eta_crlb is None or eta_crlb > max_eta_sigma_deg:
        bound = "is infinite" if eta_crlb is None else f"{eta_crlb:.3g} deg exceeds"
        return (
            f"eta not separable: its Cramer-Rao bound for this geometry and noise {bound} "
            f"the {max_eta_sigma_deg:g} deg required"
        )
    return None


# ---------------------------------------------------------------------------- estimate


def estimate_calibration(
    observations: Sequence[CalibrationObservation],
    *,
    eta_prior: EtaPrior | None = None,
    max_eta_sigma_deg: float = MAX_ETA_SIGMA_DEG,
) -> CalibrationResult:
    """eta, mu, drifts and biases with 1-sigma, bounds and residuals (see the module text).

    Raises GeometryError only when not even alpha = mu + eta/2 can be estimated, ValueError
    for non-finite data or non-positive sigmas. `eta_prior` is used only when the geometry
    refuses eta, to turn alpha into mu.
    """
    if eta_prior is not None and not (
        math.isfinite(eta_prior.eta_deg) and math.isfinite(eta_prior.sigma_deg)
    ):
        raise ValueError("eta_prior must be finite")
    data = _stack(observations)
    n = data.x0.shape[0]
    tilt, direction = _tilts(data)
    half_sums = _fit_half_sums(data)
    alpha_fit = _fit_alpha(data)
    spread = _Uncertainty.propagate(data, half_sums, alpha_fit)

    alpha = Estimate(math.degrees(alpha_fit.alpha), spread.sigma_deg(0))
    eta_rad = 2.0 * math.atan(half_sums.theta[0]) if half_sums is not None else None
    # The bounds hardly depend on where they are evaluated (a turn by eta); any eta will do.
    eta_at = eta_rad if eta_rad is not None else 0.0
    eta_crlb, mu_crlb = _crlb(data, eta_at, alpha_fit.alpha - eta_at / 2.0)
    n_tilted = int((tilt >= MIN_TILT_DEG).sum())
    refusal = _refusal(
        n,
        half_sums is None,
        n_tilted,
        _tilt_rule_met(tilt, direction),
        eta_crlb,
        max_eta_sigma_deg,
    )

    eta = mu = covariance_eta_mu = mu_source = None
    if refusal is None and eta_rad is not None:
        eta = Estimate(math.degrees(eta_rad), spread.sigma_deg(1))
        mu = Estimate(math.degrees(alpha_fit.alpha - eta_rad / 2.0), spread.sigma_deg(2))
        covariance_eta_mu = math.degrees(math.degrees(spread.covariance[1, 2]))
        mu_source = "estimated"
        message = (
            f"eta and mu estimated from {n} orientations ({n_tilted} tilted >= "
            f"{MIN_TILT_DEG:g} deg)" + ("; eta_prior not needed" if eta_prior else "")
        )
    else:
        message = f"{refusal}; alpha = mu + eta/2 = {alpha.value:.5f} +- {alpha.sigma:.5f} deg"
        if eta_prior is not None:
            mu = Estimate(
                alpha.value - eta_prior.eta_deg / 2.0,
                math.hypot(alpha.sigma, eta_prior.sigma_deg / 2.0),
            )
            mu_source = "eta_prior"
            message += f"; mu from the given eta {eta_prior.eta_deg:g} deg"
        else:
            message += "; give a known eta (eta_prior) to obtain mu"

    offsets: list[Estimate | None] = [None] * 4
    if half_sums is not None:
        offsets = [
            Estimate(float(value), float(np.sqrt(spread.covariance[row, row])))
            for row, value in enumerate(half_sums.theta[1:], start=3)
        ]
    return CalibrationResult(
        eta_deg=eta,
        mu_deg=mu,
        alpha_deg=alpha,
        eta_mu_covariance_deg2=covariance_eta_mu,
        eta_crlb_deg=eta_crlb,
        mu_crlb_deg=mu_crlb,
        drift_x_dph=offsets[0],
        drift_y_dph=offsets[1],
        accel_bias_x_g=offsets[2],
        accel_bias_y_g=offsets[3],
        eta_separable=eta is not None,
        mu_source=mu_source,
        message=message,
        n_orientations=n,
        n_tilted=n_tilted,
        max_tilt_deg=float(tilt.max()),
        sigma_scale={
            "gyro": float(spread.group_scale[0]),
            "accel": float(spread.group_scale[1]),
            "alpha": spread.alpha_scale,
        },
        # Half-sums and half-differences of two equal-noise positions are independent, so
        # the two fits' chi-squares add (with their degrees of freedom), with the caller's
        # sigmas: the test of the noise model that the calibration checks judge.
        residual_chi2=alpha_fit.chi2 + (half_sums.chi2 if half_sums is not None else 0.0),
        residual_dof=alpha_fit.dof + (half_sums.dof if half_sums is not None else 0),
        residuals=_residuals(data, tilt, direction, half_sums, alpha_fit, spread.alpha_weights),
    )


@dataclass(frozen=True)
class _Uncertainty:
    """Covariance of (alpha, then if fitted eta, mu, drift x/y, bias x/y), radians and the
    offsets' units, and the noise scales that went into it."""

    covariance: FloatArray
    group_scale: FloatArray
    alpha_scale: float
    alpha_weights: FloatArray  # the angle weights with the scaled group sigmas

    @classmethod
    def propagate(
        cls, data: _Stacked, half_sums: _HalfSumFit | None, alpha_fit: _AlphaFit
    ) -> _Uncertainty:
        group_scale = half_sums.group_scale if half_sums is not None else np.ones(2)
        n = data.x0.shape[0]
        variance = np.broadcast_to((data.sigma * group_scale[None, :, None]) ** 2, (2, n, 2, 2))
        alpha_weights = alpha_fit.weights / group_scale[None, :] ** 2
        chi2_alpha = float((alpha_weights * alpha_fit.deviation**2).sum())
        alpha_scale = _noise_scale(chi2_alpha, alpha_fit.dof)
        # Each row is an estimate's derivative with respect to the RAW means.
        rows = [alpha_fit.jacobian * alpha_scale]
        if half_sums is not None:
            t = half_sums.theta[0]
            eta_row = half_sums.jacobian[0] * 2.0 / (1.0 + t * t)  # eta = 2 atan(t)
            rows += [eta_row, rows[0] - eta_row / 2.0, *half_sums.jacobian[1:]]
        gradient = np.stack(rows).reshape(len(rows), -1)
        covariance = (gradient * variance.reshape(-1)) @ gradient.T
        return cls(covariance, group_scale, alpha_scale, alpha_weights)

    def sigma_deg(self, row: int) -> float:
        return math.degrees(math.sqrt(self.covariance[row, row]))


def _residuals(
    data: _Stacked,
    tilt: FloatArray,
    direction: FloatArray,
    half_sums: _HalfSumFit | None,
    alpha_fit: _AlphaFit,
    alpha_weights: FloatArray,
) -> tuple[OrientationResidual, ...]:
    deviation = alpha_fit.deviation
    normalized_angle = deviation * np.sqrt(alpha_weights)
    out = []
    for k in range(data.x0.shape[0]):
        half_sum = half_sum_normalized = None
        worst = 0.0
        if half_sums is not None:
            residual, normalized = half_sums.residual[k].ravel(), half_sums.normalized[k].ravel()
            half_sum = dict(zip(SENSOR_CHANNELS, map(float, residual), strict=True))
            half_sum_normalized = dict(zip(SENSOR_CHANNELS, map(float, normalized), strict=True))
            worst = float(np.abs(normalized).max())
        used = alpha_fit.weights[k] > 0
        angle = {
            s: float(np.degrees(deviation[k, i])) if used[i] else None
            for i, s in enumerate(_SENSORS)
        }
        angle_normalized = {
            s: float(normalized_angle[k, i]) if used[i] else None for i, s in enumerate(_SENSORS)
        }
        worst = max(worst, float(np.abs(normalized_angle[k]).max()))
        attitude = data.attitude[k]
        out.append(
            OrientationResidual(
                index=k,
                azimuth_deg=float(attitude[0]),
                pitch_deg=float(attitude[1]),
                roll_deg=float(attitude[2]),
                tilt_deg=float(tilt[k]),
                tilt_direction_deg=float(direction[k]),
                half_sum=half_sum,
                half_sum_normalized=half_sum_normalized,
                angle_deg=angle,
                angle_normalized=angle_normalized,
                outlier=worst > OUTLIER_LIMIT,
            )
        )
    return tuple(out)
