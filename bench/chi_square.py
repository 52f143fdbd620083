"""Chi-square quantiles without scipy.stats' start-up cost.

`scipy.stats` imports every distribution it has (over a second here) and the bench needs one
quantile. scipy.stats computes `chi2.ppf(p, dof)` as `2 * gammaincinv(dof / 2, p)` (its
`chi2_gen._ppf`); this is that expression on `scipy.special`, imported on the first call, so
a command that never judges a verdict never pays for it and one that does pays less.
"""

from __future__ import annotations


def chi2_ppf(probability: float, dof: float) -> float:
    """The `probability` quantile of chi-square with `dof` degrees of freedom (NaN for
    dof <= 0 or a probability outside 0..1), as `scipy.stats.chi2.ppf` gives it."""
    from scipy.special import gammaincinv

    return 2.0 * float(gammaincinv(dof / 2.0, probability))
