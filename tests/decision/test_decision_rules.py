"""The guarded and the simple rule on constructed errors whose statistics are known exactly,
and the consumer's risk they state against a seeded Monte Carlo."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.config.plan import load_plan
from bench.decision.rules import (
    AccuracyLimits,
    Decision,
    guarded,
    guarded_consumer_risk,
    rule_codes,
    simple,
    simple_consumer_risk,
)

LIMITS = AccuracyLimits(rms_deg=0.1, mean_deg=0.05, max_abs_deg=0.3, confidence=0.9)
ACCEPTANCE = Path(__file__).resolve().parents[2] / "fixtures" / "plans" / "acceptance.toml"


def alternating(amplitude: float, n: int = 20) -> np.ndarray:
    """+a, -a, ...: mean 0, RMS exactly a, max a."""
    return amplitude * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)


def outcome(result, name: str) -> str:
    return next(check.outcome for check in result.checks if check.name == name)


def test_a_unit_well_within_the_limit_is_proven_good() -> None:
    # RMS 0.07 over 20: the 90 % bound is 0.07 * sqrt(20 / chi2.ppf(0.1, 20)) = 0.0888.
    result = guarded(alternating(0.07), LIMITS)
    assert (result.outcome, result.shown, result.accepted) == ("pass", "pass", True)
    rms = next(c for c in result.checks if c.name == "azimuth_rms_deg")
    assert rms.estimate == pytest.approx(0.07)
    assert rms.bound == pytest.approx(0.07 * math.sqrt(20 / 12.442609), rel=1e-6)


def test_within_the_limit_but_not_proven_is_marginal_and_not_accepted() -> None:
    result = guarded(alternating(0.09), LIMITS)  # bound 0.114 > 0.1
    assert (result.outcome, result.shown, result.accepted) == ("marginal", "not proven", False)
    assert outcome(result, "azimuth_rms_deg") == "marginal"
    # The simple rule takes the estimate: accepted, with its consumer's risk beside it.
    plain = simple(alternating(0.09), LIMITS)
    assert (plain.outcome, plain.accepted) == ("pass", True)
    assert 0.5 < plain.consumer_risk < 0.6  # chi2(20) at its own mean: about 0.55


def test_beyond_the_limit_fails_under_both_rules() -> None:
    for rule in (guarded, simple):
        assert rule(alternating(0.11), LIMITS).outcome == "fail"


def test_the_mean_check_catches_a_bias_the_rms_allows() -> None:
    errors = 0.06 + alternating(0.01)  # RMS 0.061 < 0.1, mean 0.06 > 0.05
    result = guarded(errors, LIMITS)
    assert outcome(result, "azimuth_rms_deg") == "pass"
    assert outcome(result, "azimuth_mean_deg") == "fail"
    assert result.outcome == "fail"


def test_a_mean_within_its_limit_but_not_proven_is_marginal() -> None:
    # mean 0.04, std 0.0513 (n = 20): bound 0.04 + 1.328 * 0.0513 / sqrt(20) = 0.0552 > 0.05.
    errors = 0.04 + alternating(0.05)
    assert outcome(guarded(errors, LIMITS), "azimuth_mean_deg") == "marginal"


def test_a_single_huge_error_fails_the_max_check() -> None:
    errors = np.zeros(20)
    errors[7] = 0.31
    for rule in (guarded, simple):
        result = rule(errors, LIMITS)
        assert outcome(result, "azimuth_max_abs_deg") == "fail"
        assert result.outcome == "fail"


def test_all_errors_zero_pass() -> None:
    assert guarded(np.zeros(8), LIMITS).outcome == "pass"
    assert simple(np.zeros(8), LIMITS).outcome == "pass"


def test_one_error_cannot_prove_the_mean() -> None:
    assert guarded([0.01], LIMITS).outcome == "marginal"


def test_codes_agree_with_the_single_unit_verdict_row_by_row() -> None:
    rows = np.stack([alternating(a) for a in (0.0, 0.07, 0.09, 0.11)])
    codes = rule_codes("guarded", rows, LIMITS)
    assert [Decision(int(c)).label for c in codes] == [guarded(row, LIMITS).outcome for row in rows]
    with pytest.raises(ValueError, match="decision rule"):
        rule_codes("lenient", rows, LIMITS)


def test_results_are_json_ready() -> None:
    record = json.loads(json.dumps(simple(alternating(0.05), LIMITS).as_dict()))
    assert record["rule"] == "simple" and len(record["checks"]) == 3


def test_limits_from_the_shipped_plan() -> None:
    plan = load_plan(ACCEPTANCE)
    limits = AccuracyLimits.from_plan(plan.limits, mean_deg=0.05)
    assert (limits.rms_deg, limits.mean_deg, limits.max_abs_deg, limits.confidence) == (
        0.1,
        0.05,
        0.3,
        0.9,
    )


def test_guarded_consumer_risk_at_the_limit_is_one_minus_the_confidence() -> None:
    for n in (4, 8, 20):
        assert guarded_consumer_risk(n, 0.1, 0.1, 0.9) == pytest.approx(0.1, abs=1e-12)


@pytest.mark.parametrize("bad_ratio", [1.0, 1.2])
def test_stated_consumer_risks_against_a_monte_carlo(bad_ratio: float) -> None:
    # Independent normal errors at the bad RMS, n = 20: how often each RMS check accepts.
    rng = np.random.default_rng(21)
    runs, n = 20_000, 20
    errors = bad_ratio * 0.1 * rng.standard_normal((runs, n))
    rms = np.sqrt(np.mean(errors**2, axis=1))
    for risk, accepted in (
        (simple_consumer_risk(n, 0.1, bad_ratio * 0.1), rms <= 0.1),
        (guarded_consumer_risk(n, 0.1, bad_ratio * 0.1, 0.9), rms * 1.267824 <= 0.1),
    ):
        se = math.sqrt(risk * (1 - risk) / runs)
        assert abs(accepted.mean() - risk) < 3 * se


def test_the_mean_bound_may_have_its_own_confidence() -> None:
    # mean 0.04, std 0.0513 (n = 20): at 90 % the bound is 0.0552 (marginal); at 60 % it is
    # 0.04 + t(0.6, 19) std / sqrt(20) = 0.0429, within. The RMS bound keeps the 90 %.
    from scipy.stats import chi2, t

    errors = 0.04 + alternating(0.05)
    result = guarded(errors, replace(LIMITS, mean_confidence=0.6))
    mean = next(check for check in result.checks if check.name == "azimuth_mean_deg")
    rms = next(check for check in result.checks if check.name == "azimuth_rms_deg")
    std = float(np.std(errors, ddof=1))
    assert mean.bound == pytest.approx(0.04 + t.ppf(0.6, 19) * std / math.sqrt(20))
    assert mean.outcome == "pass"
    root_mean_square = float(np.sqrt(np.mean(errors**2)))
    assert rms.bound == pytest.approx(root_mean_square * math.sqrt(20 / chi2.ppf(0.1, 20)))
