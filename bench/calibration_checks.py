"""The calibration's own checks: is the estimate as sure as the data allow, do the data fit
the model, and does the unit hold what was written.

A calibration run measures a unit before its eta and mu are known, so acceptance checks
would fail it by design (an uncompensated eta moves every azimuth by eta/2); that run's
report shows them skipped, and these checks, beside the self-test, are its verdict. Each
is declared once by its step (bench.run.steps.calibration_data, calibration_write), judged
by its rule in RULES into the acceptance checks' record
(`bench.run.checks.Check`), so the console, calibration.json and the database show both alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from bench import calibration as cal
from bench.calibration_noise import MuTypeB
from bench.distributions import chi2_ppf
from bench.run import checks as c
from bench.run.steps import calibration_data, calibration_write

# The estimator's sigma is the Cramer-Rao bound when its noise model holds (it is efficient);
# it grows above the bound only when the residuals refute the noise model (the sigmas are then
# scaled up) or the geometry wastes information. Half as much again is far beyond either
# ordinary case, yet well below what an eta/2 azimuth error budget notices.
SIGMA_BOUND_FACTOR = 1.5
# The residuals' chi-square fails above this quantile of its distribution. A correctly
# modelled unit then fails one calibration in a thousand by chance, which costs a repeated
# run. With the calibration plan's 62 degrees of freedom the limit is chi2/dof = 1.65: errors
# the unit's own 1 Hz samples do not show (a drift change between the positions, correlated
# noise, a table attitude error) that make the residuals 1.3 times the sigmas fail half the
# calibrations, 1.5 times 94 % of them. Not the estimator's own 1 % level: that one decides
# only whether to widen the reported sigmas, where a false alarm costs nothing.
CHI2_QUANTILE = 0.999


@dataclass(frozen=True)
class StoredCalibration:
    """What SET_CAL and GET_CAL gave: `read_back` is GET_CAL's fields (None when the unit
    refused to store), `expected_crc32` the crc32 of the 16 bytes written (ICD A.6)."""

    expected_crc32: int
    read_back: Mapping[str, Any] | None
    detail: str

    @property
    def verified(self) -> bool:
        return self.read_back is not None and self.read_back["crc32"] == self.expected_crc32


@dataclass(frozen=True)
class CalibrationOutcome:
    """Everything the checks judge: the estimate, and the write if one was asked for."""

    result: cal.CalibrationResult
    stored: StoredCalibration | None  # None: not asked to write (no --write)
    mu_type_b: MuTypeB | None = None  # the stated uncertainties the mu check reports beside


def _sigma_check(
    name: str,
    estimate: cal.Estimate | None,
    bound: float | None,
    result: cal.CalibrationResult,
    type_b: MuTypeB | None = None,
) -> c.Check:
    """The statistical sigma against the bound (the bound knows only the samples' noise, so
    a type B term has no place in the comparison; it is reported beside it)."""
    if estimate is None or bound is None:
        return c.not_delivered(name, f"not estimated: {result.message}")
    combined = ""
    if type_b is not None:
        total = math.hypot(estimate.sigma, type_b.combined_deg)
        combined = f"; with type B {type_b.combined_deg:.4g} deg combined {total:.4g} deg"
    return c.check_limit(
        name,
        estimate.sigma,
        SIGMA_BOUND_FACTOR * bound,
        "deg",
        detail=f"statistical {estimate.sigma / bound:.3f} x its Cramer-Rao bound {bound:.4g} "
        f"deg (limit {SIGMA_BOUND_FACTOR:g} x){combined}",
    )


def eta_sigma(name: str, outcome: CalibrationOutcome) -> c.Check:
    result = outcome.result
    return _sigma_check(name, result.eta_deg, result.eta_crlb_deg, result)


def mu_sigma(name: str, outcome: CalibrationOutcome) -> c.Check:
    result = outcome.result
    # A mu from an eta known elsewhere has no bound of this geometry to be judged against.
    estimated = result.mu_deg if result.mu_source == "estimated" else None
    return _sigma_check(name, estimated, result.mu_crlb_deg, result, outcome.mu_type_b)


def residual_chi2(name: str, outcome: CalibrationOutcome) -> c.Check:
    result = outcome.result
    dof = result.residual_dof
    if dof < 1:
        return c.skipped(name, "no degrees of freedom left for the residuals")
    return c.check_limit(
        name,
        result.residual_chi2,
        chi2_ppf(CHI2_QUANTILE, dof),
        "",
        detail=f"{dof} degrees of freedom, chi2/dof {result.residual_chi2 / dof:.3f}; "
        f"limit its {CHI2_QUANTILE:.1%} quantile",
    )


def _orientation_name(residual: cal.OrientationResidual) -> str:
    """`#3 (az 45, pitch -7.071, roll 7.071) 5.2 sigma`: where and how far off."""
    normalized = [
        *(residual.half_sum_normalized or {}).values(),
        *(v for v in residual.angle_normalized.values() if v is not None),
    ]
    worst = max((abs(v) for v in normalized), default=math.nan)
    # + 0.0 turns a table's -0.0 into 0.0 for the reader.
    return (
        f"#{residual.index} (az {residual.azimuth_deg:g}, pitch {residual.pitch_deg + 0.0:g}, "
        f"roll {residual.roll_deg + 0.0:g}) {worst:.1f} sigma"
    )


def outlier_orientations(name: str, outcome: CalibrationOutcome) -> c.Check:
    """An orientation whose residual is beyond cal.OUTLIER_LIMIT did not measure what the
    model predicts there (the table moved, a disturbance): its data are suspect."""
    flagged = [r for r in outcome.result.residuals if r.outlier]
    detail = (
        ", ".join(map(_orientation_name, flagged))
        if flagged
        else f"none beyond {cal.OUTLIER_LIMIT:g} sigma"
    )
    return c.check_limit(name, float(len(flagged)), 0.0, "", detail=detail)


def write_read_back(name: str, outcome: CalibrationOutcome) -> c.Check:
    stored = outcome.stored
    if not outcome.result.eta_separable:
        return c.skipped(name, "nothing to write: eta not estimated")
    if stored is None:
        return c.skipped(name, "not written (no --write)")
    read_back = None if stored.read_back is None else stored.read_back["crc32"]
    return c.check_expected(name, read_back, stored.expected_crc32, stored.detail)


Rule = Callable[[str, CalibrationOutcome], c.Check]

# How each check the calibration's steps declare is judged.
RULES: dict[str, Rule] = {
    "eta_sigma_deg": eta_sigma,
    "mu_sigma_deg": mu_sigma,
    "residual_chi2": residual_chi2,
    "outlier_orientations": outlier_orientations,
    "write_read_back": write_read_back,
}
# The checks in the order they are shown: the estimate's, then the write's.
CALIBRATION_CHECKS = (*calibration_data.CHECKS, *calibration_write.CHECKS)


def calibration_checks(outcome: CalibrationOutcome) -> list[c.Check]:
    return [RULES[spec.name](spec.name, outcome) for spec in CALIBRATION_CHECKS]
