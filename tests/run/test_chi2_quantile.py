"""bench.chi_square.chi2_ppf against scipy.stats.chi2.ppf, the library it stands in for."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from bench.chi_square import chi2_ppf

PROBABILITIES = [1e-9, 0.001, 0.05, 0.1, 0.5, 0.9, 0.95, 0.999, 1 - 1e-9]


@pytest.mark.parametrize("dof", [*range(1, 40), 50, 99, 100, 250.5, 1000, 0.5])
def test_the_quantiles_are_scipy_stats_own(dof: float) -> None:
    for p in PROBABILITIES:
        assert chi2_ppf(p, dof) == pytest.approx(float(chi2.ppf(p, dof)), rel=1e-14, abs=0)


def test_seeded_random_arguments_agree() -> None:
    rng = np.random.default_rng(20261217)
    for p, dof in zip(rng.uniform(0, 1, 500), rng.uniform(0.1, 500, 500), strict=True):
        assert chi2_ppf(p, dof) == pytest.approx(float(chi2.ppf(p, dof)), rel=1e-14, abs=0)


def test_the_ends_and_invalid_arguments() -> None:
    assert chi2_ppf(0.0, 3) == 0.0 and chi2_ppf(1.0, 3) == math.inf
    assert math.isnan(chi2_ppf(0.5, 0)) and math.isnan(chi2_ppf(1.5, 3))
    # A known value: the median of chi-square with 2 dof is 2 ln 2.
    assert chi2_ppf(0.5, 2) == pytest.approx(2 * math.log(2), rel=1e-15)
