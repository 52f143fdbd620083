"""Checks with their limits, statistics of the errors, and the verdict they add up to.

Each check is declared once with its limit and comparison (in the manner of OpenHTF's
measurements and validators) and judged into a record the report, the JUnit file and the
database all share. A statistic that passes on its estimate but not on its upper confidence
bound is `marginal`: the unit met the limit on this sample, but the sample is too small or
too close to the limit to be confident it always will.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from bench.distributions import chi2_ppf

Outcome = Literal["pass", "fail", "marginal", "skipped", "error"]

# The order in which a unit verdict is decided: the worst outcome present wins.
_SEVERITY: dict[str, int] = {"pass": 0, "skipped": 0, "marginal": 1, "fail": 2, "error": 3}


@dataclass(frozen=True)
class Check:
    name: str
    value: float | str | bool | None
    limit: float | str | bool | None
    comparison: str
    unit: str
    outcome: Outcome
    detail: str = ""

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class ErrorStatistics:
    """Statistics of one error series; `rms_upper_bound` is one-sided at `confidence`."""

    n: int
    mean: float | None
    std: float | None
    rms: float | None
    max_abs: float | None
    rms_upper_bound: float | None
    confidence: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def rms_upper_bound(rms: float, n: int, confidence: float) -> float:
    """One-sided upper confidence bound on the true RMS of zero-mean normal errors.

    n * rms^2 / sigma^2 follows chi-square with n degrees of freedom, so the bound is
    sqrt(n * rms^2 / chi2.ppf(1 - confidence, n)).
    """
    if n < 1:
        return math.nan
    return math.sqrt(n * rms * rms / chi2_ppf(1.0 - confidence, n))


def error_statistics(errors: Sequence[float], confidence: float) -> ErrorStatistics:
    values = np.asarray(errors, dtype=float)
    n = int(values.size)
    if n == 0:  # JSON has no NaN: statistics of nothing are null
        return ErrorStatistics(0, None, None, None, None, None, confidence)
    rms = float(np.sqrt(np.mean(values**2)))
    return ErrorStatistics(
        n=n,
        mean=float(values.mean()),
        std=float(values.std(ddof=1)) if n > 1 else 0.0,
        rms=rms,
        max_abs=float(np.max(np.abs(values))),
        rms_upper_bound=rms_upper_bound(rms, n, confidence),
        confidence=confidence,
    )


def check_limit(
    name: str,
    value: float,
    limit: float,
    unit: str,
    *,
    absolute: bool = False,
    upper_bound: float | None = None,
    detail: str = "",
) -> Check:
    """`value` (or its magnitude) must not exceed `limit`; `upper_bound` may make it marginal."""
    if value is None or math.isnan(value):  # the unit gave nothing to judge
        return Check(name, None, limit, "abs<=" if absolute else "<=", unit, "fail", detail)
    magnitude = abs(value) if absolute else value
    if magnitude > limit:
        outcome: Outcome = "fail"
    elif upper_bound is not None and upper_bound > limit:
        outcome = "marginal"
        detail = detail or f"{upper_bound:.4g} {unit} upper bound exceeds the limit"
    else:
        outcome = "pass"
    return Check(name, value, limit, "abs<=" if absolute else "<=", unit, outcome, detail)


def check_expected(name: str, value: object, expected: object, detail: str = "") -> Check:
    """A behaviour check: the unit must show `expected` (a flag, a NAK code, a pass)."""
    outcome: Outcome = "pass" if value == expected else "fail"
    return Check(name, value, expected, "==", "", outcome, detail)  # type: ignore[arg-type]


def skipped(name: str, reason: str) -> Check:
    return Check(name, None, None, "", "", "skipped", reason)


def failed_to_run(name: str, reason: str) -> Check:
    """The bench could not judge this (the run ended early): an error, not the unit's fault."""
    return Check(name, None, None, "", "", "error", reason)


def not_delivered(name: str, reason: str) -> Check:
    """The run went to its end but the unit gave nothing to judge: the unit fails."""
    return Check(name, None, None, "", "", "fail", reason)


def verdict(checks: Sequence[Check]) -> str:
    """The worst outcome among the checks; a unit with no checks at all is an error."""
    if not checks:
        return "error"
    worst = max(checks, key=lambda check: _SEVERITY[check.outcome])
    return "pass" if worst.outcome == "skipped" else worst.outcome


def run_verdict(unit_verdicts: Sequence[str]) -> str:
    if not unit_verdicts:
        return "error"
    return max(unit_verdicts, key=lambda outcome: _SEVERITY[outcome])


def exit_code(run_outcome: str) -> int:
    """0 every unit passed (marginal included), 1 any failed, 3 the run could not finish."""
    return {"pass": 0, "marginal": 0, "fail": 1, "error": 3}[run_outcome]
