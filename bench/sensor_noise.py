"""The slow part of a sensor's noise: bias instability and rate random walk.

Beside the white noise of each 1 Hz sample (angle random walk for a gyro), a real sensor's
bias wanders: flicker ("bias instability", B), whose Allan deviation is flat at
sqrt(2 ln 2 / pi) B = 0.664 B, and a random walk of the rate ("rate random walk", K), whose
Allan variance grows as K^2 tau / 3 (IEEE Std 952, annex C). docs/characterization.md
derives what follows.

Flicker has no finite-state generator, so it is built from a sum of first-order Gauss-Markov
processes with log-spaced correlation times T_k = 10^(k/2) s, k = 0..9 (1 s to 3.2e4 s),
each of the same variance q^2. A Gauss-Markov process of variance q^2 has the one-sided PSD
4 q^2 T / (1 + (2 pi f T)^2); summed over T spaced by a factor r (density 1 / ln r per unit
of ln T) this is q^2 / (f ln r) between 1 / (2 pi T_max) and 1 / (2 pi T_min), a 1/f PSD
h / f with h = q^2 / ln r. Its Allan variance is 2 ln 2 h, and setting that to
(0.664 B)^2 = (2 ln 2 / pi) B^2 gives q^2 = B^2 ln r / pi. The exact Allan variance of the
sum (`bias_instability_allan_variance`, from the closed form of one process) is within 1.5 %
of (0.664 B)^2 for tau from 32 s to 2000 s and falls below it under 16 s, where the fastest
process (T = 1 s) is reached; this is the read-off range a 600 s record can show.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# sigma_Allan = BIAS_INSTABILITY_FACTOR * B on the flicker floor (IEEE Std 952).
BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
# Correlation times of the Gauss-Markov processes that make up the flicker, half a decade apart.
CORRELATION_SPACING = math.sqrt(10.0)
CORRELATION_TIMES_S = CORRELATION_SPACING ** np.arange(10, dtype=np.float64)
SECONDS_PER_HOUR = 3600.0
# ICD A.5: the indexer turns the cluster in 6 s between the two windows of a measurement.
INDEXING_S = 6.0


def gauss_markov_variance(bias_instability: float) -> float:
    """q^2 of each process, so that the sum's Allan deviation is flat at 0.664 B."""
    return bias_instability**2 * math.log(CORRELATION_SPACING) / math.pi


def gauss_markov_allan_variance(
    tau_s: ArrayLike, variance: float, correlation_s: float
) -> FloatArray:
    """Allan variance of one Gauss-Markov process (autocovariance q^2 exp(-|t| / T)), exact:
    q^2 (T / tau)^2 (2 x - 3 + 4 e^-x - e^-2x), x = tau / T. For tau << T it is
    (2 q^2 / T) tau / 3, a rate random walk; for tau >> T, 2 q^2 T / tau, white noise."""
    x = np.asarray(tau_s, dtype=np.float64) / correlation_s
    return variance * (2 * x - 3 + 4 * np.exp(-x) - np.exp(-2 * x)) / x**2


def bias_instability_allan_variance(tau_s: ArrayLike, bias_instability: float) -> FloatArray:
    """Allan variance of the emulator's flicker of bias instability B at each tau."""
    q2 = gauss_markov_variance(bias_instability)
    return sum(
        (gauss_markov_allan_variance(tau_s, q2, float(t)) for t in CORRELATION_TIMES_S),
        start=np.zeros(np.shape(tau_s)),
    )


def allan_variance(
    tau_s: ArrayLike,
    white_sigma: float = 0.0,
    bias_instability: float = 0.0,
    rrw_per_sqrt_s: float = 0.0,
) -> FloatArray:
    """The model's Allan variance at tau for 1 Hz samples: white noise (sigma per sample) /
    tau, plus the flicker of `bias_instability_allan_variance`, plus K^2 tau / 3."""
    tau = np.asarray(tau_s, dtype=np.float64)
    return (
        white_sigma**2 / tau
        + bias_instability_allan_variance(tau, bias_instability)
        + rrw_per_sqrt_s**2 * tau / 3.0
    )


def rrw_per_sqrt_s(rrw_per_sqrt_h: float) -> float:
    """A rate random walk given per sqrt(hour) (deg/h/sqrt(h)) as per sqrt(second)."""
    return rrw_per_sqrt_h / math.sqrt(SECONDS_PER_HOUR)


def window_difference_variance(
    window_s: float, start_to_start_s: float, bias_instability: float, rrw_per_sqrt_s: float = 0.0
) -> float:
    """Variance of (mean of window B - mean of window A) of the slow noise, two windows of
    `window_s` whose starts are `start_to_start_s` apart: what the index positions of one
    measurement see of it. Per process 2 (Var(mean) - Cov(A, B)) with
    Var(mean) = 2 q^2 (T / tau)^2 (tau / T - 1 + e^(-tau / T)) and
    Cov = q^2 (T / tau)^2 e^(-D / T) (e^(tau / T) + e^(-tau / T) - 2); a rate random walk
    adds K^2 (D - tau / 3)."""
    tau, gap = window_s, start_to_start_s
    q2 = gauss_markov_variance(bias_instability)
    total = rrw_per_sqrt_s**2 * (gap - tau / 3.0)
    for t in CORRELATION_TIMES_S:
        x = tau / t
        mean_variance = 2 * q2 * (x - 1 + math.exp(-x)) / x**2
        covariance = q2 * math.exp(-gap / t) * (math.exp(x) + math.exp(-x) - 2) / x**2
        total += 2 * (mean_variance - covariance)
    return total


def drift_change_sigma_dph(
    sample_s: float,
    indexing_s: float,
    random_change_dph: float = 0.0,
    bias_instability: float = 0.0,
    rrw_per_sqrt_s: float = 0.0,
) -> float:
    """1-sigma of the change of a gyro's drift between a measurement's two index positions
    (windows of `sample_s`, `indexing_s` apart): a profile's random drift change and what its
    slow noise leaves between the windows, independent, so in quadrature."""
    slow = window_difference_variance(
        sample_s, sample_s + indexing_s, bias_instability, rrw_per_sqrt_s
    )
    return math.sqrt(random_change_dph**2 + slow)


class SlowNoise:
    """The slow noise of a set of channels through one measurement, its state carried from
    one sample instant to the next (across the indexing gap too).

    Each channel has its bias instability and rate random walk (per sqrt(second)); a channel
    with neither stays zero and draws nothing. The Gauss-Markov states start from their
    stationary distribution and the random walk from zero at the first instant: the offset
    a walk has reached before a measurement is part of the unit's constant drift.
    """

    def __init__(
        self,
        bias_instability: Sequence[float],
        rrw_per_sqrt_s: Sequence[float],
        rng: np.random.Generator,
    ):
        self._q = np.sqrt([gauss_markov_variance(b) for b in bias_instability])
        self._k = np.asarray(rrw_per_sqrt_s, dtype=np.float64)
        self._rng = rng
        self._active = (self._q > 0) | (self._k > 0)
        self._t: float | None = None
        self._markov = np.zeros((CORRELATION_TIMES_S.size, self._q.size))
        self._walk = np.zeros(self._q.size)

    @property
    def active(self) -> bool:
        return bool(self._active.any())

    def at(self, instants_s: FloatArray) -> FloatArray:
        """The noise at each instant (increasing, after every earlier call's): n x channels."""
        out = np.zeros((len(instants_s), self._q.size))
        channels = self._active
        if not channels.any():
            return out
        q, k = self._q[channels], self._k[channels]
        times = CORRELATION_TIMES_S[:, None]
        for row, t in enumerate(instants_s):
            shape = (times.size, q.size)
            if self._t is None:
                self._markov[:, channels] = self._rng.standard_normal(shape) * q
            else:
                dt = float(t) - self._t
                decay = np.exp(-dt / times)
                step = np.sqrt(1.0 - decay**2) * q
                self._markov[:, channels] = (
                    decay * self._markov[:, channels] + self._rng.standard_normal(shape) * step
                )
                self._walk[channels] += self._rng.standard_normal(q.size) * k * math.sqrt(dt)
            self._t = float(t)
            out[row, channels] = self._markov[:, channels].sum(axis=0) + self._walk[channels]
        return out
