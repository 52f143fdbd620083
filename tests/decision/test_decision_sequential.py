"""The truncated SPRT: its boundaries against Wald's closed form and the normal likelihood,
its decisions on constructed errors, and its risks in a seeded Monte Carlo."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import norm

from bench.decision.rules import AccuracyLimits, Decision
from bench.decision.sequential import (
    Reason,
    SequentialDesign,
    decide,
    decision_path,
    sequential_codes,
    wald_boundaries,
)

LIMITS = AccuracyLimits(rms_deg=0.1, mean_deg=0.05, max_abs_deg=0.3, confidence=0.9)
DESIGN = SequentialDesign(full_orientations=20)


def with_sum_of_squares(sum_sq: float, n: int) -> np.ndarray:
    """n errors of alternating sign (mean 0) whose squares add up to sum_sq."""
    return math.sqrt(sum_sq / n) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)


def normal_llr(errors: np.ndarray, sigma0: float, sigma1: float) -> float:
    return float(np.sum(norm.logpdf(errors, 0, sigma1) - norm.logpdf(errors, 0, sigma0)))


def test_wald_thresholds_are_the_closed_form() -> None:
    bounds = wald_boundaries(DESIGN, 0.1)
    assert bounds.log_a == pytest.approx(math.log(0.95 / 0.01))
    assert bounds.log_b == pytest.approx(math.log(0.05 / 0.99))


@pytest.mark.parametrize("n", [4, 8, 12, 16])
def test_boundaries_in_squares_are_where_the_normal_likelihood_ratio_meets_wald(n: int) -> None:
    bounds = wald_boundaries(DESIGN, 0.1)
    at_fail = with_sum_of_squares(bounds.fail_above(n), n)
    assert normal_llr(at_fail, 0.05, 0.1) == pytest.approx(bounds.log_a, abs=1e-9)
    if bounds.pass_below(n) > 0:
        at_pass = with_sum_of_squares(bounds.pass_below(n), n)
        assert normal_llr(at_pass, 0.05, 0.1) == pytest.approx(bounds.log_b, abs=1e-9)


def test_looks_are_block_ends_and_the_truncation() -> None:
    assert DESIGN.looks() == [4, 8, 12, 16, 20]
    assert SequentialDesign(full_orientations=22).looks() == [4, 8, 12, 16, 20, 22]


def test_a_design_that_cannot_work_is_refused() -> None:
    for bad in ({"good_rms_ratio": 1.0}, {"alpha": 0.6, "beta": 0.5}, {"min_orientations": 0}):
        with pytest.raises(ValueError):
            SequentialDesign(full_orientations=20, **bad)


def test_just_inside_the_pass_boundary_passes_just_outside_continues() -> None:
    bounds = wald_boundaries(DESIGN, 0.1)
    inside = decide(with_sum_of_squares(bounds.pass_below(8) * 0.999, 8), DESIGN, LIMITS)
    outside = decide(with_sum_of_squares(bounds.pass_below(8) * 1.001, 8), DESIGN, LIMITS)
    assert (inside.decision, inside.reason) == ("pass", "rms_good")
    assert (outside.decision, outside.reason) == ("continue", "undecided")
    assert inside.llr <= inside.llr_pass_below < outside.llr


def test_reaching_the_fail_boundary_fails() -> None:
    bounds = wald_boundaries(DESIGN, 0.1)
    entry = decide(with_sum_of_squares(bounds.fail_above(4) * 1.001, 4), DESIGN, LIMITS)
    assert (entry.decision, entry.reason) == ("fail", "rms_bad")


def test_a_max_error_fails_at_once_even_before_the_minimum() -> None:
    design = replace(DESIGN, min_orientations=8)
    errors = np.array([0.0, 0.0, 0.35, 0.0])
    entry = decide(errors, design, LIMITS)
    assert (entry.decision, entry.reason) == ("fail", "max_abs")
    assert decide(np.zeros(4), design, LIMITS).reason == "too_few"


def test_a_mean_proven_beyond_its_limit_fails_early() -> None:
    # RMS 0.07 sits between the boundaries at 8; the mean 0.07 is far beyond 0.05.
    errors = 0.07 + with_sum_of_squares(8 * 0.001**2, 8)
    entry = decide(errors, DESIGN, LIMITS)
    assert (entry.decision, entry.reason) == ("fail", "mean_bad")


def test_a_pass_also_needs_the_guarded_rule() -> None:
    # RMS 0.0455 passes the SPRT at 8, but the mean 0.038 with a std of 0.0267 has the bound
    # 0.038 + 1.415 * 0.0267 / sqrt(8) = 0.0514 > 0.05: not proven, so the test goes on.
    errors = 0.038 + with_sum_of_squares(8 * 0.025**2, 8)
    entry = decide(errors, DESIGN, LIMITS)
    assert entry.sum_sq_deg2 <= entry.pass_below_deg2
    assert entry.decision == "continue"


def test_undecided_at_the_full_list_gets_the_fixed_sample_rule() -> None:
    # RMS 0.08 at every look: inside the boundaries (at 16: 0.1024 < 0.1043 deg^2), and at
    # 20 within the limit but its bound 0.08 * 1.2678 = 0.1014 is not: marginal.
    errors = with_sum_of_squares(20 * 0.08**2, 20)
    path = decision_path(errors, DESIGN, LIMITS)
    assert [entry.orientations for entry in path] == [4, 8, 12, 16, 20]
    assert [entry.decision for entry in path[:-1]] == ["continue"] * 4
    assert (path[-1].decision, path[-1].reason) == ("marginal", "truncation")
    assert path[-1].pass_below_deg2 is None
    simple_end = decision_path(errors, replace(DESIGN, rule="simple"), LIMITS)[-1]
    assert simple_end.decision == "pass"


def test_the_path_stops_at_the_first_decision_and_is_json_ready() -> None:
    errors = np.concatenate([np.zeros(8), np.full(12, 0.25)])
    path = decision_path(errors, DESIGN, LIMITS)
    assert [entry.decision for entry in path] == ["continue", "pass"]
    json.dumps([entry.as_dict() for entry in path])


def test_the_array_form_agrees_with_the_path() -> None:
    rng = np.random.default_rng(31)
    errors = 0.08 * rng.standard_normal((200, 20))
    decision, reason, stopped = sequential_codes(errors, DESIGN, LIMITS)
    rows = zip(errors[:40], decision[:40], reason[:40], stopped[:40], strict=True)
    for row, code, why, n in rows:
        last = decision_path(row, DESIGN, LIMITS)[-1]
        assert (last.decision, last.reason, last.orientations) == (
            Decision(int(code)).label,
            Reason(int(why)).label,
            n,
        )


def test_risks_of_a_long_truncation_stay_within_walds_bounds() -> None:
    # Barely truncated (100 orientations), independent normal errors: Wald's inequalities
    # alpha' <= alpha / (1 - beta) and beta' <= beta / (1 - alpha) hold with block looks.
    design = replace(DESIGN, full_orientations=100)
    limits = replace(LIMITS, mean_deg=10.0, max_abs_deg=10.0)
    rng = np.random.default_rng(32)
    runs = 4_000
    for sigma, wrong, bound in (
        (0.05, Decision.FAIL, 0.01 / 0.95),
        (0.10, Decision.PASS, 0.05 / 0.99),
    ):
        decision, _, _ = sequential_codes(sigma * rng.standard_normal((runs, 100)), design, limits)
        rate = float(np.mean(decision == wrong))
        assert rate <= bound + 3 * math.sqrt(bound * (1 - bound) / runs)


def test_looks_use_at_least_one_minus_beta_unless_the_design_says_otherwise() -> None:
    # RMS 0.077 at every look: undecided through 16; at 20 its bound is 0.0976 at 90 % but
    # 0.1045 at 95 % (= 1 - beta, the default): marginal, unless the design asks for 90 %.
    errors = with_sum_of_squares(20 * 0.077**2, 20)
    assert DESIGN.rule_limits(LIMITS).confidence == pytest.approx(0.95)
    assert decision_path(errors, DESIGN, LIMITS)[-1].decision == "marginal"
    at_plan = replace(DESIGN, confidence=0.9)
    assert decision_path(errors, at_plan, LIMITS)[-1].decision == "pass"


def test_a_mean_at_its_limit_is_accepted_within_the_bonferroni_bound_of_the_looks() -> None:
    # Each look where a pass is possible may wrongly prove the mean with probability up to
    # 1 - confidence: over the five looks at 95 % at most 25 %. Stricter looks accept less.
    rng = np.random.default_rng(33)
    runs = 3_000
    errors = 0.05 + 0.035 * rng.standard_normal((runs, 20))
    accepted = {
        confidence: float(
            np.mean(
                sequential_codes(errors, replace(DESIGN, confidence=confidence), LIMITS)[0]
                == Decision.PASS
            )
        )
        for confidence in (0.90, 0.95)
    }
    assert accepted[0.95] <= 5 * 0.05
    assert accepted[0.95] < accepted[0.90]


FOUR_UNITS = replace(
    DESIGN, confidence=0.97, mean_confidence=0.95, pass_rms_ratios=(0.0, 0.47, 0.62, 0.645)
)


def test_a_designs_own_pass_boundary_replaces_walds_line() -> None:
    # At 8 orientations the boundary is 8 (0.47 x 0.1)^2 = 0.017672 deg^2, not Wald's 0.0171;
    # its llr is the normal likelihood ratio of errors exactly on it.
    boundary = 8 * (0.47 * 0.1) ** 2
    inside = decide(with_sum_of_squares(boundary * 0.999, 8), FOUR_UNITS, LIMITS)
    outside = decide(with_sum_of_squares(boundary * 1.001, 8), FOUR_UNITS, LIMITS)
    assert (inside.decision, inside.reason) == ("pass", "rms_good")
    assert (outside.decision, outside.reason) == ("continue", "undecided")
    assert inside.pass_below_deg2 == pytest.approx(boundary)
    on_it = with_sum_of_squares(boundary, 8)
    assert inside.llr_pass_below == pytest.approx(normal_llr(on_it, 0.05, 0.1))
    assert FOUR_UNITS.rule_limits(LIMITS) == replace(LIMITS, confidence=0.97, mean_confidence=0.95)


def test_a_pass_ratio_of_zero_allows_no_pass_at_that_look() -> None:
    # 4 errors of 0.01 deg: far inside any RMS bound, but the design has no pass at 4.
    entry = decide(with_sum_of_squares(4 * 0.01**2, 4), FOUR_UNITS, LIMITS)
    assert (entry.decision, entry.pass_below_deg2) == ("continue", 0.0)


def test_pass_ratios_must_fit_the_looks() -> None:
    with pytest.raises(ValueError, match="4 looks before the truncation, not 3"):
        replace(FOUR_UNITS, pass_rms_ratios=(0.0, 0.47, 0.62))
    with pytest.raises(ValueError, match="below the bad RMS"):
        replace(FOUR_UNITS, pass_rms_ratios=(0.0, 0.47, 0.62, 1.0))


def test_inside_a_block_a_max_error_still_fails_under_the_designs_boundaries() -> None:
    # The run looks at a unit inside a block when an error is beyond the max limit.
    entry = decide(np.array([0.01, -0.02, 0.01, 0.0, 0.01, 0.4]), FOUR_UNITS, LIMITS)
    assert (entry.decision, entry.reason) == ("fail", "max_abs")
