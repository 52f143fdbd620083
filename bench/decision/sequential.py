"""A truncated sequential probability ratio test on the squared azimuth errors, in blocks.

Hypotheses on the unit's true RMS (over the plan's orientations): H0 good, sigma0 = good x
limit, against H1 bad, sigma1 = bad x limit. For zero-mean normal errors the log-likelihood
ratio after n errors with sum of squares S is

    llr = S k / 2 - n ln(sigma1 / sigma0),   k = 1 / sigma0^2 - 1 / sigma1^2,

and Wald's boundaries ln B = ln(beta / (1 - alpha)) (accept H0: pass) and
ln A = ln((1 - beta) / alpha) (accept H1: fail) become two parallel lines in S:

    pass when S <= 2 ln B / k + n s,   fail when S >= 2 ln A / k + n s,
    s = ln(sigma1^2 / sigma0^2) / k   (the slope, in deg^2 per orientation).

Looks come only after a complete block (balanced headings: see `bench.decision.blocks`),
from `min_orientations` on; the plan's full list is the truncation, where the fixed-sample
rule (`bench.decision.rules`) decides. A design may set its own pass boundary at each look
(`pass_rms_ratios`) in place of Wald's line, and the mean's bound its own confidence. Beside
the RMS: a max error beyond its limit fails at
any look, the mean fails when its lower bound at 1 - alpha is beyond its limit, and a pass
also needs the fixed-sample rule's pass on the errors so far (under the guarded rule: every
check proven). Derivation, risks and the Monte Carlo behind them: docs/decision.md.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass, replace
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.decision.bounds import mean_abs_lower_bound
from bench.decision.rules import RULES, AccuracyLimits, Decision, rule_codes, summary_statistics

IntArray = NDArray[np.integer[Any]]


class Reason(IntEnum):
    """Why a look decided what it did."""

    TOO_FEW = 0  # fewer than min_orientations: only the max check may stop
    UNDECIDED = 1  # between the boundaries
    MAX_ABS = 2  # an error beyond the max limit: fails at once
    RMS_BAD = 3  # the sum of squares reached the fail boundary
    MEAN_BAD = 4  # |mean| proven beyond its limit
    RMS_GOOD = 5  # the sum of squares reached the pass boundary and the rule passes
    TRUNCATION = 6  # the plan's full list: the fixed-sample rule decides

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True)
class SequentialDesign:
    """What a plan declares about its sequential test (defaults: issue 13)."""

    full_orientations: int
    good_rms_ratio: float = 0.5
    bad_rms_ratio: float = 1.0
    alpha: float = 0.01  # producer's risk: a good unit fails
    beta: float = 0.05  # consumer's risk: a bad unit passes
    block_size: int = 4
    min_orientations: int = 4
    rule: str = "guarded"  # the fixed-sample rule at truncation and behind every pass
    # The confidence of that rule's bounds at every look. None: the plan's, but at least
    # 1 - beta, because at the truncation the guarded rule alone accepts a unit at the bad
    # RMS with probability 1 - confidence (docs/decision.md).
    confidence: float | None = None
    # The mean's bound at every look may have its own confidence; None: the one above.
    mean_confidence: float | None = None
    # The pass boundary at each look before the truncation, as the RMS over the limit: pass
    # when S <= n (ratio x limit)^2 (0: no pass at that look). None: Wald's pass line.
    # docs/decision.md derives one for the shipped plan's list, for the slowest of four units.
    pass_rms_ratios: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not 0 < self.good_rms_ratio < self.bad_rms_ratio:
            raise ValueError("the good RMS must be positive and below the bad RMS")
        if not (0 < self.alpha < 1 and 0 < self.beta < 1 and self.alpha + self.beta < 1):
            raise ValueError("alpha and beta must be in (0, 1) with alpha + beta < 1")
        if self.block_size < 1 or self.full_orientations < self.block_size:
            raise ValueError("the block size must be at least 1 and at most the full list")
        if not 1 <= self.min_orientations <= self.full_orientations:
            raise ValueError("min_orientations must be between 1 and the full list")
        if self.rule not in RULES:
            raise ValueError(f"rule must be one of {', '.join(RULES)}, not {self.rule!r}")
        for name in ("confidence", "mean_confidence"):
            value = getattr(self, name)
            if value is not None and not 0 < value < 1:
                raise ValueError(f"{name} must be in (0, 1)")
        if self.pass_rms_ratios is not None:
            interim = len(self.looks()) - 1
            if len(self.pass_rms_ratios) != interim:
                raise ValueError(
                    f"pass_rms_ratios needs one ratio for each of the {interim} looks before "
                    f"the truncation, not {len(self.pass_rms_ratios)}"
                )
            if any(not 0 <= ratio < self.bad_rms_ratio for ratio in self.pass_rms_ratios):
                raise ValueError("each pass ratio must be at least 0 and below the bad RMS")

    def rule_limits(self, limits: AccuracyLimits) -> AccuracyLimits:
        """The plan's limits with the confidence this design's looks use."""
        confidence = self.confidence
        if confidence is None:
            confidence = max(limits.confidence, 1.0 - self.beta)
        return replace(limits, confidence=confidence, mean_confidence=self.mean_confidence)

    def pass_below(self, bounds: Boundaries, rms_limit_deg: float, n: int) -> float:
        """The pass boundary in S (deg^2) after n orientations (before the truncation).
        Between looks (a max error looked at inside a block) the last look's ratio holds."""
        if self.pass_rms_ratios is None:
            return bounds.pass_below(n)
        reached = bisect.bisect_right(self.looks(), n)
        ratio = self.pass_rms_ratios[reached - 1] if reached else 0.0
        return n * (ratio * rms_limit_deg) ** 2

    def looks(self) -> list[int]:
        """The orientation counts after which the test decides: every complete block, and
        the full list (the truncation) even if it ends inside a block."""
        ends = list(range(self.block_size, self.full_orientations + 1, self.block_size))
        return ends if ends[-1] == self.full_orientations else [*ends, self.full_orientations]


@dataclass(frozen=True)
class Boundaries:
    """Wald's boundaries as lines in the sum of squared errors (deg^2)."""

    k: float  # 1/deg^2
    slope: float  # deg^2 per orientation
    pass_intercept: float  # deg^2, negative
    fail_intercept: float  # deg^2, positive
    log_a: float
    log_b: float
    log_ratio: float  # ln(sigma1 / sigma0)

    def pass_below(self, n: int) -> float:
        return self.pass_intercept + self.slope * n

    def fail_above(self, n: int) -> float:
        return self.fail_intercept + self.slope * n

    def llr(self, sum_sq: ArrayLike, n: int) -> NDArray[np.floating[Any]]:
        return np.asarray(sum_sq) * self.k / 2.0 - n * self.log_ratio


def wald_boundaries(design: SequentialDesign, rms_limit_deg: float) -> Boundaries:
    sigma0 = design.good_rms_ratio * rms_limit_deg
    sigma1 = design.bad_rms_ratio * rms_limit_deg
    k = 1.0 / sigma0**2 - 1.0 / sigma1**2
    log_a = math.log((1.0 - design.beta) / design.alpha)
    log_b = math.log(design.beta / (1.0 - design.alpha))
    log_ratio = math.log(sigma1 / sigma0)
    return Boundaries(
        k=k,
        slope=2.0 * log_ratio / k,
        pass_intercept=2.0 * log_b / k,
        fail_intercept=2.0 * log_a / k,
        log_a=log_a,
        log_b=log_b,
        log_ratio=log_ratio,
    )


def _look(
    errors: NDArray[np.floating[Any]], design: SequentialDesign, limits: AccuracyLimits
) -> tuple[IntArray, IntArray]:
    """(Decision, Reason) for each row of errors (..., n) at a look after n errors."""
    n = errors.shape[-1]
    shape = errors.shape[:-1]
    limits = design.rule_limits(limits)
    decision = np.full(shape, Decision.CONTINUE, dtype=np.int8)
    reason = np.full(shape, Reason.TOO_FEW, dtype=np.int8)

    def settle(where: NDArray[np.bool_], what: Decision, why: Reason) -> None:
        fresh = where & (decision == Decision.CONTINUE)
        decision[fresh], reason[fresh] = what, why

    settle(np.max(np.abs(errors), axis=-1) > limits.max_abs_deg, Decision.FAIL, Reason.MAX_ABS)
    if n >= design.full_orientations:
        codes = rule_codes(design.rule, errors, limits)
        for code in (Decision.FAIL, Decision.MARGINAL, Decision.PASS):
            settle(codes == code, code, Reason.TRUNCATION)
        return decision, reason
    if n < design.min_orientations:
        return decision, reason
    bounds = wald_boundaries(design, limits.rms_deg)
    sum_sq = np.sum(errors**2, axis=-1)
    settle(sum_sq >= bounds.fail_above(n), Decision.FAIL, Reason.RMS_BAD)
    mean_low = mean_abs_lower_bound(errors, 1.0 - design.alpha)
    settle(mean_low > limits.mean_deg, Decision.FAIL, Reason.MEAN_BAD)
    good = (sum_sq <= design.pass_below(bounds, limits.rms_deg, n)) & (
        rule_codes(design.rule, errors, limits) == Decision.PASS
    )
    settle(good, Decision.PASS, Reason.RMS_GOOD)
    reason[decision == Decision.CONTINUE] = Reason.UNDECIDED
    return decision, reason


def sequential_codes(
    errors: ArrayLike, design: SequentialDesign, limits: AccuracyLimits
) -> tuple[IntArray, IntArray, IntArray]:
    """For rows of the full list of errors (..., full): the final Decision, the Reason and
    the number of orientations at which the test stopped."""
    values = np.asarray(errors, dtype=np.float64)
    if values.shape[-1] < design.full_orientations:
        raise ValueError("the Monte Carlo form needs the plan's full list of errors")
    shape = values.shape[:-1]
    decision = np.zeros(shape, dtype=np.int8)
    reason = np.zeros(shape, dtype=np.int8)
    stopped_at = np.zeros(shape, dtype=np.int16)
    for n in design.looks():
        code, why = _look(values[..., :n], design, limits)
        fresh = (decision == Decision.CONTINUE) & (code != Decision.CONTINUE)
        decision[fresh], reason[fresh], stopped_at[fresh] = code[fresh], why[fresh], n
    return decision, reason, stopped_at


@dataclass(frozen=True)
class PathEntry:
    """One look of the decision path, for the report (JSON-ready by `as_dict`)."""

    orientations: int
    sum_sq_deg2: float
    rms_deg: float
    llr: float
    llr_pass_below: float
    llr_fail_above: float
    pass_below_deg2: float | None
    fail_above_deg2: float | None
    mean_deg: float
    mean_abs_lower_bound_deg: float
    max_abs_deg: float
    decision: str
    reason: str

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def decide(errors: ArrayLike, design: SequentialDesign, limits: AccuracyLimits) -> PathEntry:
    """The look after the errors so far (one unit, finite errors, after a complete block)."""
    values = np.asarray(errors, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        raise ValueError("one unit's errors so far are a non-empty 1-d series")
    n = int(values.size)
    code, why = _look(values, design, limits)
    bounds = wald_boundaries(design, limits.rms_deg)
    stats = summary_statistics(values, limits.confidence)
    sum_sq = float(np.sum(values**2))
    sequential = design.min_orientations <= n < design.full_orientations
    pass_below = design.pass_below(bounds, limits.rms_deg, n) if sequential else None
    return PathEntry(
        orientations=n,
        sum_sq_deg2=sum_sq,
        rms_deg=float(stats.rms),
        llr=float(bounds.llr(sum_sq, n)),
        # Wald's ln B, or the llr on the design's own pass boundary where it has one.
        llr_pass_below=(
            bounds.log_b
            if design.pass_rms_ratios is None or pass_below is None
            else float(bounds.llr(pass_below, n))
        ),
        llr_fail_above=bounds.log_a,
        pass_below_deg2=pass_below,
        fail_above_deg2=bounds.fail_above(n) if sequential else None,
        mean_deg=float(stats.mean),
        mean_abs_lower_bound_deg=float(mean_abs_lower_bound(values, 1.0 - design.alpha)),
        max_abs_deg=float(stats.max_abs),
        decision=Decision(int(code)).label,
        reason=Reason(int(why)).label,
    )


def decision_path(
    errors: ArrayLike, design: SequentialDesign, limits: AccuracyLimits
) -> list[PathEntry]:
    """Every look the errors reach, up to and including the first that decides."""
    values = np.asarray(errors, dtype=np.float64)
    path: list[PathEntry] = []
    for n in design.looks():
        if n > values.size:
            break
        path.append(decide(values[:n], design, limits))
        if path[-1].decision != Decision.CONTINUE.label:
            break
    return path
