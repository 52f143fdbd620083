"""The two declared decision rules on a unit's azimuth errors, and what each risks.

- `guarded`: a unit is accepted only when every accuracy check is proven within its limit
  at the plan's confidence: the RMS by its chi-square upper bound, the mean by its t-based
  upper bound on |mean|, the max error by itself (every result seen is within or not). An
  estimate beyond a limit fails; estimates within but a bound beyond is `marginal`, shown as
  "not proven" and not accepted.
- `simple`: each estimate against its limit (ISO 14253-1's "simple acceptance"), with the
  consumer's risk beside it: the probability that a unit whose true RMS is the bad RMS (by
  default exactly at the limit) is accepted by the RMS check with this many orientations.

The `*_codes` functions take errors of shape (..., n) and return one `Decision` per row, so
the sequential test and the Monte Carlo use the same arithmetic as a single unit's verdict.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.decision.bounds import mean_abs_upper_bound, mean_and_std, rms_bound_factor
from bench.distributions import chi2_cdf

IntArray = NDArray[np.integer[Any]]


class Decision(IntEnum):
    """Ordered by severity, so the worst of several checks is their maximum."""

    CONTINUE = 0
    PASS = 1
    MARGINAL = 2
    FAIL = 3

    @property
    def label(self) -> str:
        return self.name.lower()


# How a verdict is shown to the operator; `marginal` is not a pass under the guarded rule.
SHOWN = {Decision.PASS: "pass", Decision.MARGINAL: "not proven", Decision.FAIL: "fail"}
RULES = ("guarded", "simple")


@dataclass(frozen=True)
class AccuracyLimits:
    """The azimuth limits the rules judge against, and the confidence of their bounds."""

    rms_deg: float
    mean_deg: float
    max_abs_deg: float
    confidence: float
    # The mean's bound may have its own confidence (a sequential design's); None: the same.
    mean_confidence: float | None = None

    @property
    def mean_bound_confidence(self) -> float:
        return self.confidence if self.mean_confidence is None else self.mean_confidence

    @classmethod
    def from_plan(cls, limits: Any, mean_deg: float | None = None) -> AccuracyLimits:
        """From a plan's `[limits]` (bench.config.plan.Limits); `mean_deg` overrides its mean."""
        return cls(
            rms_deg=limits.azimuth_rms_deg,
            mean_deg=limits.azimuth_mean_deg if mean_deg is None else mean_deg,
            max_abs_deg=limits.azimuth_max_abs_deg,
            confidence=limits.rms_confidence,
        )


@dataclass(frozen=True)
class CheckDecision:
    name: str
    estimate: float
    bound: float | None
    limit: float
    outcome: str

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class RuleResult:
    """One unit's accuracy verdict under a rule, JSON-ready by `as_dict`."""

    rule: str
    n: int
    outcome: str
    shown: str
    accepted: bool
    checks: tuple[CheckDecision, ...]
    consumer_risk: float | None = None
    consumer_risk_at_rms_deg: float | None = None

    def as_dict(self) -> dict[str, object]:
        record = asdict(self)
        record["checks"] = [check.as_dict() for check in self.checks]
        return record


@dataclass(frozen=True)
class Summary:
    """The statistics every rule judges, with their bounds at the rule's confidence."""

    rms: NDArray[np.floating[Any]]
    mean: NDArray[np.floating[Any]]
    max_abs: NDArray[np.floating[Any]]
    rms_bound: NDArray[np.floating[Any]]
    mean_bound: NDArray[np.floating[Any]]


def summary_statistics(
    errors: ArrayLike, confidence: float, mean_confidence: float | None = None
) -> Summary:
    """The statistics; the mean's bound at `mean_confidence` if given, else at `confidence`."""
    values = np.asarray(errors, dtype=np.float64)
    n = values.shape[-1]
    if n == 0:
        raise ValueError("a decision needs at least one error")
    rms = np.sqrt(np.mean(values**2, axis=-1))
    mean, _ = mean_and_std(values)
    return Summary(
        rms=rms,
        mean=mean,
        max_abs=np.max(np.abs(values), axis=-1),
        rms_bound=rms * rms_bound_factor(n, confidence),
        mean_bound=mean_abs_upper_bound(
            values, confidence if mean_confidence is None else mean_confidence
        ),
    )


def _judge(estimate: ArrayLike, bound: ArrayLike | None, limit: float) -> IntArray:
    """Fail beyond the limit; with a bound, marginal unless the bound is within too."""
    estimate = np.asarray(estimate)
    codes = np.where(estimate > limit, Decision.FAIL, Decision.PASS)
    if bound is not None:
        unproven = (estimate <= limit) & (np.asarray(bound) > limit)
        codes = np.where(unproven, Decision.MARGINAL, codes)
    return codes.astype(np.int8)


def _check_codes(stats: Summary, limits: AccuracyLimits, proven: bool) -> dict[str, IntArray]:
    return {
        "azimuth_rms_deg": _judge(stats.rms, stats.rms_bound if proven else None, limits.rms_deg),
        "azimuth_mean_deg": _judge(
            np.abs(stats.mean), stats.mean_bound if proven else None, limits.mean_deg
        ),
        "azimuth_max_abs_deg": _judge(stats.max_abs, None, limits.max_abs_deg),
    }


def _worst(codes: Mapping[str, IntArray]) -> IntArray:
    return np.maximum.reduce(list(codes.values()))


def _statistics(errors: ArrayLike, limits: AccuracyLimits) -> Summary:
    return summary_statistics(errors, limits.confidence, limits.mean_bound_confidence)


def guarded_codes(errors: ArrayLike, limits: AccuracyLimits) -> IntArray:
    """The guarded rule's Decision for each row of errors (..., n)."""
    return _worst(_check_codes(_statistics(errors, limits), limits, proven=True))


def simple_codes(errors: ArrayLike, limits: AccuracyLimits) -> IntArray:
    """The simple rule's Decision (pass or fail) for each row of errors (..., n)."""
    return _worst(_check_codes(_statistics(errors, limits), limits, proven=False))


def rule_codes(rule: str, errors: ArrayLike, limits: AccuracyLimits) -> IntArray:
    if rule not in RULES:
        raise ValueError(f"decision rule must be one of {', '.join(RULES)}, not {rule!r}")
    return guarded_codes(errors, limits) if rule == "guarded" else simple_codes(errors, limits)


def simple_consumer_risk(n: int, limit_deg: float, bad_rms_deg: float) -> float:
    """P(the simple rule's RMS check accepts) for n independent zero-mean normal errors of
    true RMS `bad_rms_deg`: n rms^2 / bad^2 is chi-square(n), accepted when rms <= limit."""
    return chi2_cdf(n * (limit_deg / bad_rms_deg) ** 2, n)


def guarded_consumer_risk(n: int, limit_deg: float, bad_rms_deg: float, confidence: float) -> float:
    """The same for the guarded rule's RMS check, accepted when rms * factor <= limit. At a
    bad RMS equal to the limit it is 1 - confidence, by the bound's construction."""
    factor = rms_bound_factor(n, confidence)
    return chi2_cdf(n * (limit_deg / (factor * bad_rms_deg)) ** 2, n)


def _result(
    rule: str, errors: ArrayLike, limits: AccuracyLimits, bad_rms_deg: float | None
) -> RuleResult:
    values = np.asarray(errors, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError("one unit's errors are a 1-d series")
    proven = rule == "guarded"
    stats = _statistics(values, limits)
    codes = _check_codes(stats, limits, proven)
    estimates = {
        "azimuth_rms_deg": (stats.rms, stats.rms_bound, limits.rms_deg),
        "azimuth_mean_deg": (stats.mean, stats.mean_bound, limits.mean_deg),
        "azimuth_max_abs_deg": (stats.max_abs, None, limits.max_abs_deg),
    }
    checks = tuple(
        CheckDecision(
            name,
            float(estimate),
            float(bound) if bound is not None and proven else None,
            limit,
            Decision(int(codes[name])).label,
        )
        for name, (estimate, bound, limit) in estimates.items()
    )
    outcome = Decision(int(_worst(codes)))
    bad = limits.rms_deg if bad_rms_deg is None else bad_rms_deg
    n = int(values.size)
    risk = (
        guarded_consumer_risk(n, limits.rms_deg, bad, limits.confidence)
        if proven
        else simple_consumer_risk(n, limits.rms_deg, bad)
    )
    return RuleResult(
        rule=rule,
        n=n,
        outcome=outcome.label,
        shown=SHOWN[outcome],
        accepted=outcome is Decision.PASS,
        checks=checks,
        consumer_risk=risk,
        consumer_risk_at_rms_deg=bad,
    )


def guarded(
    errors: ArrayLike, limits: AccuracyLimits, bad_rms_deg: float | None = None
) -> RuleResult:
    """One unit's verdict under the guarded rule (finite errors, at least one)."""
    return _result("guarded", errors, limits, bad_rms_deg)


def simple(
    errors: ArrayLike, limits: AccuracyLimits, bad_rms_deg: float | None = None
) -> RuleResult:
    """One unit's verdict under the simple rule, with its consumer's risk at `bad_rms_deg`
    (default: a unit exactly at the RMS limit)."""
    return _result("simple", errors, limits, bad_rms_deg)
