"""Confidence bounds on the statistics of a series of azimuth errors, along its last axis.

The RMS bound is the one the verdict uses today (`bench.run.checks.rms_upper_bound`), taken
here as a factor so it applies to an array of RMS values at once. The mean's bounds are
t-based bounds on |mean|, one-sided (derivation in docs/decision.md): for mu >= 0 the event
mu <= xbar + t s/sqrt(n) implies mu <= |xbar| + t s/sqrt(n), so
U = |xbar| + t_{c, n-1} s / sqrt(n) covers |mu| with probability at least c, with equality
only as |mu| grows against s / sqrt(n): exactly the case that matters at the limit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.distributions import t_ppf
from bench.run.checks import rms_upper_bound

FloatArray = NDArray[np.floating[Any]]


def rms_bound_factor(n: int, confidence: float) -> float:
    """The one-sided upper bound on the true RMS over the sample RMS, at `confidence`."""
    return rms_upper_bound(1.0, n, confidence)


def t_factor(n: int, confidence: float) -> float:
    """t_{confidence, n-1} / sqrt(n): the mean's bound is |mean| +- this times the std."""
    if n < 2:
        return math.inf
    return t_ppf(confidence, n - 1) / math.sqrt(n)


def mean_and_std(errors: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Mean and sample standard deviation (ddof 1) along the last axis; a single error has
    no spread to estimate, and its std is taken as infinite so that no bound is proven."""
    values = np.asarray(errors, dtype=np.float64)
    mean = values.mean(axis=-1)
    if values.shape[-1] < 2:
        return mean, np.full_like(mean, np.inf)
    return mean, values.std(axis=-1, ddof=1)


def mean_abs_upper_bound(errors: ArrayLike, confidence: float) -> FloatArray:
    """Upper bound on |true mean| at `confidence` (inf for a single error)."""
    mean, std = mean_and_std(errors)
    n = np.asarray(errors).shape[-1]
    return np.abs(mean) + std * t_factor(n, confidence)


def mean_abs_lower_bound(errors: ArrayLike, confidence: float) -> FloatArray:
    """Lower bound on |true mean| at `confidence`: beyond a limit, the mean is proven bad."""
    mean, std = mean_and_std(errors)
    n = np.asarray(errors).shape[-1]
    return np.abs(mean) - std * t_factor(n, confidence)
