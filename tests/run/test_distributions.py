"""bench.distributions against scipy.stats, the library it stands in for."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2, t

from bench.distributions import chi2_cdf, chi2_ppf, t_ppf

PROBABILITIES = [1e-9, 0.001, 0.05, 0.1, 0.5, 0.9, 0.95, 0.999, 1 - 1e-9]
DOFS = [*range(1, 40), 50, 99, 100, 250.5, 1000, 0.5]


@pytest.mark.parametrize("dof", DOFS)
def test_the_quantiles_are_scipy_stats_own(dof: float) -> None:
    for p in PROBABILITIES:
        assert chi2_ppf(p, dof) == pytest.approx(float(chi2.ppf(p, dof)), rel=1e-14, abs=0)
        assert t_ppf(p, dof) == pytest.approx(float(t.ppf(p, dof)), rel=1e-12, abs=0)


@pytest.mark.parametrize("dof", DOFS)
def test_the_chi_square_distribution_function_is_scipy_stats_own(dof: float) -> None:
    for x in (0.0, 1e-6, 0.5, dof, 3 * dof + 1, 10 * dof + 50):
        assert chi2_cdf(x, dof) == pytest.approx(float(chi2.cdf(x, dof)), rel=1e-13, abs=1e-300)
    assert chi2_cdf(-1.0, dof) == float(chi2.cdf(-1.0, dof)) == 0.0


def test_seeded_random_arguments_agree() -> None:
    rng = np.random.default_rng(20261217)
    for p, dof in zip(rng.uniform(0, 1, 500), rng.uniform(0.1, 500, 500), strict=True):
        assert chi2_ppf(p, dof) == pytest.approx(float(chi2.ppf(p, dof)), rel=1e-14, abs=0)
        assert t_ppf(p, dof) == pytest.approx(float(t.ppf(p, dof)), rel=1e-12, abs=0)
        x = float(chi2.ppf(p, dof))
        assert chi2_cdf(x, dof) == pytest.approx(p, rel=1e-9, abs=1e-12)


def test_the_ends_and_invalid_arguments() -> None:
    assert chi2_ppf(0.0, 3) == 0.0 and chi2_ppf(1.0, 3) == math.inf
    assert math.isnan(chi2_ppf(0.5, 0)) and math.isnan(chi2_ppf(1.5, 3))
    # Known values: the median of chi-square with 2 dof is 2 ln 2; its cdf is 1 - e^(-x/2).
    assert chi2_ppf(0.5, 2) == pytest.approx(2 * math.log(2), rel=1e-15)
    assert chi2_cdf(3.0, 2) == pytest.approx(1 - math.exp(-1.5), rel=1e-15)
    # Student's t with 1 dof is Cauchy: its 0.75 quantile is tan(pi/4) = 1.
    assert t_ppf(0.75, 1) == pytest.approx(1.0, rel=1e-14)
