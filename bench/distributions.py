"""The few distribution functions the bench needs, without scipy.stats' start-up cost.

`scipy.stats` imports every distribution it has (over a second here) and the bench needs
three functions. Each is the expression scipy.stats itself evaluates, on `scipy.special`,
imported on the first call, so a command that never judges a verdict never pays for it and
one that does pays less:
- `chi2.ppf(p, k)` is `2 * gammaincinv(k / 2, p)` (its `chi2_gen._ppf`);
- `chi2.cdf(x, k)` is `gammainc(k / 2, x / 2)` (`chi2_gen._cdf`, through `chdtr`);
- `t.ppf(p, df)` is `stdtrit(df, p)` (`t_gen._ppf`).
"""

from __future__ import annotations


def chi2_ppf(probability: float, dof: float) -> float:
    """The `probability` quantile of chi-square with `dof` degrees of freedom (NaN for
    dof <= 0 or a probability outside 0..1), as `scipy.stats.chi2.ppf` gives it."""
    from scipy.special import gammaincinv

    return 2.0 * float(gammaincinv(dof / 2.0, probability))


def chi2_cdf(x: float, dof: float) -> float:
    """P(chi-square with `dof` degrees of freedom <= x), as `scipy.stats.chi2.cdf` gives it."""
    from scipy.special import gammainc

    return float(gammainc(dof / 2.0, max(x, 0.0) / 2.0))


def t_ppf(probability: float, dof: float) -> float:
    """The `probability` quantile of Student's t with `dof` degrees of freedom, as
    `scipy.stats.t.ppf` gives it."""
    from scipy.special import stdtrit

    return float(stdtrit(dof, probability))
