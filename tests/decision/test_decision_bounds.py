"""The RMS and mean bounds against scipy's distributions (cdf where the code uses ppf) and a
seeded Monte Carlo of their coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2
from scipy.stats import t as student_t

from bench.decision.bounds import (
    mean_abs_lower_bound,
    mean_abs_upper_bound,
    rms_bound_factor,
    t_factor,
)


@pytest.mark.parametrize("n", [1, 4, 8, 20])
@pytest.mark.parametrize("confidence", [0.90, 0.95])
def test_rms_bound_factor_is_the_chi_square_quantile(n: int, confidence: float) -> None:
    # The true RMS sigma is below rms * factor exactly when n rms^2 / sigma^2 exceeds
    # n / factor^2: that must happen with probability `confidence`.
    factor = rms_bound_factor(n, confidence)
    assert chi2.sf(n / factor**2, n) == pytest.approx(confidence, abs=1e-12)


@pytest.mark.parametrize("n", [2, 4, 8, 20])
def test_t_factor_is_the_one_sided_t_quantile(n: int) -> None:
    assert student_t.cdf(t_factor(n, 0.9) * math.sqrt(n), n - 1) == pytest.approx(0.9, abs=1e-12)


def test_mean_bound_covers_a_mean_far_from_zero_at_its_confidence() -> None:
    # Far from zero (|mu| = 20 sigma / sqrt(n)) the one-sided bound is exact: coverage 0.90.
    rng = np.random.default_rng(11)
    runs, n, sigma = 20_000, 8, 0.02
    mu = 20 * sigma / math.sqrt(n)
    errors = mu + sigma * rng.standard_normal((runs, n))
    covered = mean_abs_upper_bound(errors, 0.9) >= mu
    se = math.sqrt(0.9 * 0.1 / runs)
    assert abs(covered.mean() - 0.9) < 3 * se
    # And its lower bound excludes the true |mean| as often as the other tail: 10 %.
    above = mean_abs_lower_bound(errors, 0.9) > mu
    assert abs(above.mean() - 0.1) < 3 * se


def test_mean_bound_is_conservative_at_zero_mean() -> None:
    rng = np.random.default_rng(12)
    errors = 0.02 * rng.standard_normal((5_000, 8))
    assert np.all(mean_abs_upper_bound(errors, 0.9) >= 0.0)


def test_bounds_of_zero_errors_are_zero_and_of_one_error_unbounded() -> None:
    assert mean_abs_upper_bound(np.zeros(8), 0.9) == 0.0
    assert mean_abs_upper_bound([0.01], 0.9) == math.inf
    assert mean_abs_lower_bound([0.01], 0.9) == -math.inf
