"""Allan deviation of a unit's own 1 Hz samples, and the noise terms read off it.

Pure arithmetic, no I/O. The input is a list of records, each one index position's 1 Hz
samples of one measurement: a record is contiguous only within itself (between the positions
the indexer turns the cluster, between measurements the bench waits), so records are never
joined end to end; the step at a join would be read as a huge low-frequency noise.

- Each record first loses its own mean. That removes the earth rate and gravity component
  that flips sign with the index position, the drift and the bias, exactly, whatever the
  unit's true eta, mu and drift are; subtracting the model's expected value instead would
  need them. The Allan variance is blind to a constant anyway; removing it keeps the
  library's frequency-to-phase sum small (no digits lost) and the white noise per sample a
  spread about the record's own level.
- The overlapping Allan variance of each record at octave-spaced tau comes from `allantools`
  (the well-kept library, golden-tested against Stable32); the records' variances are pooled
  at each tau weighted by their number of terms, and the equivalent degrees of freedom
  (Greenhall's, `allantools.edf_greenhall`, for the noise type that dominates that tau) of
  the independent records add up. The interval is the chi-square one of
  `allantools.confidence_interval` at 68.3 %.
- The noise terms are fitted to the pooled Allan variance by weighted least squares (IEEE Std
  952 annex C): sigma^2(tau) = N^2 / tau + (0.664 B)^2 + K^2 tau / 3, coefficients
  non-negative, each point weighted by the inverse of its variance 2 sigma^4 / edf (the model's
  sigma, iterated). The -1/2 slope line is N / sqrt(tau): the angle random walk is N, with the
  interval of its fitted variance's own degrees of freedom 2 a^2 / var(a). Bias instability
  is the flat floor of the fitted curve at its minimum, divided by 0.664
  (`sensor_noise.BIAS_INSTABILITY_FACTOR`), with its interval likewise; the measured
  curve's lowest point is reported beside it (and marked on the plot), but read alone it
  scatters about three times as much over seeds and sits high where the ARW has not died
  out (docs/characterization.md). The rate random walk is reported when the
  +1/2 line rises above the flicker floor within the record and the fitted term exceeds
  three times its standard error, else null.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

from bench import model
from bench.sensor_noise import (
    BIAS_INSTABILITY_FACTOR,
    INDEXING_S,
    SECONDS_PER_HOUR,
    drift_change_sigma_dph,
)

FloatArray = NDArray[np.float64]

# Channel name in characterization.json -> the ICD's sample field.
CHANNELS: dict[str, str] = {
    "gyro_x": "gx_dph",
    "gyro_y": "gy_dph",
    "accel_x": "ax_g",
    "accel_y": "ay_g",
}
GYROS = ("gyro_x", "gyro_y")
# 1-sigma intervals (allantools' default).
CONFIDENCE = math.erf(1 / math.sqrt(2))
# Noise exponents alpha of the frequency PSD for Greenhall's edf: white, flicker, random walk.
_ALPHAS = (0, -1, -2)
_FIT_ITERATIONS = 5
# A record shorter than this has no Allan variance worth pooling (tau = 1 needs 3 samples).
MIN_RECORD = 3


@dataclass(frozen=True)
class PooledAllan:
    """The pooled overlapping Allan variance of several records at each tau (seconds)."""

    taus_s: FloatArray
    avar: FloatArray
    n_terms: FloatArray
    # Length of each record (in samples), for the degrees of freedom.
    record_lengths: tuple[int, ...]

    @property
    def adev(self) -> FloatArray:
        return np.sqrt(self.avar)

    def edf(self, alphas: Sequence[int]) -> FloatArray:
        """Equivalent degrees of freedom at each tau for the noise exponent given there: the
        sum over the records long enough for that tau (they are independent)."""
        values = []
        for tau, alpha in zip(self.taus_s, alphas, strict=True):
            m = int(tau)
            values.append(
                sum(_record_edf(alpha, m, n) for n in self.record_lengths if n + 1 - 2 * m > 0)
            )
        return np.asarray(values, dtype=np.float64)


@functools.cache
def _record_edf(alpha: int, m: int, samples: int) -> float:
    """Greenhall's edf of one record's overlapping Allan variance (records are mostly of one
    length, so each value is computed once)."""
    import allantools

    return float(allantools.edf_greenhall(alpha, 2, m, samples + 1, overlapping=True))


def pooled_allan(records: Sequence[FloatArray], rate_hz: float = 1.0) -> PooledAllan:
    """Overlapping Allan variance of each record (mean removed) at octave tau, pooled."""
    import allantools  # only a characterisation pays for importing it

    weighted: dict[float, float] = {}
    terms: dict[float, float] = {}
    lengths = []
    for record in records:
        values = np.asarray(record, dtype=np.float64)
        if values.size < MIN_RECORD:
            continue
        lengths.append(int(values.size))
        taus, devs, _, ns = allantools.oadev(
            values - values.mean(), rate=rate_hz, data_type="freq", taus="octave"
        )
        for tau, dev, n in zip(taus, devs, ns, strict=True):
            if n > 0:
                weighted[float(tau)] = weighted.get(float(tau), 0.0) + float(n) * float(dev) ** 2
                terms[float(tau)] = terms.get(float(tau), 0.0) + float(n)
    if not terms:
        raise ValueError(f"no record of at least {MIN_RECORD} samples")
    taus_s = np.array(sorted(terms))
    n_terms = np.array([terms[t] for t in taus_s])
    avar = np.array([weighted[t] for t in taus_s]) / n_terms
    return PooledAllan(taus_s, avar, n_terms, tuple(lengths))


@dataclass(frozen=True)
class NoiseFit:
    """sigma^2(tau) = white / tau + flicker + walk * tau, with the covariance of the three."""

    white: float
    flicker: float
    walk: float
    covariance: FloatArray
    alphas: tuple[int, ...]
    edf: FloatArray

    def avar(self, tau_s: FloatArray) -> FloatArray:
        tau = np.asarray(tau_s, dtype=np.float64)
        return self.white / tau + self.flicker + self.walk * tau

    def term_edf(self, index: int) -> float:
        """Degrees of freedom of a fitted term (0 white, 1 flicker, 2 walk): 2 c^2 / var(c)."""
        value = (self.white, self.flicker, self.walk)[index]
        variance = float(self.covariance[index, index])
        return 2.0 * value**2 / variance if variance > 0 else math.inf


def _dominant_alphas(white: float, flicker: float, walk: float, taus: FloatArray) -> list[int]:
    terms = np.stack([white / taus, np.full_like(taus, flicker), walk * taus])
    return [_ALPHAS[i] for i in np.argmax(terms, axis=0)]


def fit_noise_terms(pooled: PooledAllan) -> NoiseFit:
    """Weighted non-negative least squares of the three noise terms (see the module's doc)."""
    taus = pooled.taus_s
    design = np.stack([1.0 / taus, np.ones_like(taus), taus], axis=1)
    expected = pooled.avar.copy()
    alphas = [0] * taus.size
    edf = pooled.edf(alphas)
    coefficients = np.zeros(3)
    for _ in range(_FIT_ITERATIONS):
        weights = np.sqrt(edf / 2.0) / expected  # 1 / sd of each point's variance
        coefficients, _ = nnls(design * weights[:, None], pooled.avar * weights)
        expected = np.maximum(design @ coefficients, pooled.avar.min() * 1e-6)
        new_alphas = _dominant_alphas(*coefficients, taus)
        if new_alphas != alphas:
            alphas, edf = new_alphas, pooled.edf(new_alphas)
    weights = np.sqrt(edf / 2.0) / expected
    weighted_design = design * weights[:, None]
    # Covariance of the coefficients that the fit left free (a zero one is on its bound).
    free = coefficients > 0
    covariance = np.zeros((3, 3))
    if free.any():
        block = weighted_design[:, free]
        covariance[np.ix_(free, free)] = np.linalg.pinv(block.T @ block)
    return NoiseFit(*(float(c) for c in coefficients), covariance, tuple(alphas), edf)


def _interval(value: float, edf: float) -> tuple[float, float]:
    import allantools

    if not math.isfinite(edf):
        return value, value
    low, high = allantools.confidence_interval(value, edf, ci=CONFIDENCE)
    return float(low), float(high)


@dataclass(frozen=True)
class ChannelAllan:
    """One channel's pooled Allan deviation, its intervals, the fit and the read-offs, in the
    channel's own unit (deg/h for a gyro, g for an accelerometer) and seconds."""

    pooled: PooledAllan
    fit: NoiseFit
    adev_lo: FloatArray
    adev_hi: FloatArray
    # N: the -1/2 line's value at tau = 1 s (per 1 Hz sample), with its interval.
    white: float
    white_ci: tuple[float, float]
    # The fitted curve's flat floor divided by 0.664, with its interval.
    bias_instability: float
    bias_instability_ci: tuple[float, float]
    # The measured curve's lowest point (tau, adev).
    minimum_tau_s: float
    minimum_adev: float
    # K (per sqrt(second)) when the record reaches the +1/2 slope, else None.
    rate_random_walk: float | None


def channel_allan(records: Sequence[FloatArray]) -> ChannelAllan:
    pooled = pooled_allan(records)
    fit = fit_noise_terms(pooled)
    intervals = [_interval(float(d), float(e)) for d, e in zip(pooled.adev, fit.edf, strict=True)]
    low = np.array([i[0] for i in intervals])
    high = np.array([i[1] for i in intervals])
    white = math.sqrt(fit.white)
    floor = math.sqrt(fit.flicker)
    floor_low, floor_high = _interval(floor, fit.term_edf(1))
    at = int(np.argmin(pooled.adev))
    factor = BIAS_INSTABILITY_FACTOR
    longest = float(pooled.taus_s[-1])
    # Reached: the +1/2 line rises above the floor within the record, and the fitted walk
    # is more than three times its own standard error (not the fit leaning on the last,
    # least certain point).
    walk_sigma = math.sqrt(max(float(fit.covariance[2, 2]), 0.0))
    reached = fit.walk * longest >= fit.flicker and fit.walk > 3.0 * walk_sigma > 0
    return ChannelAllan(
        pooled=pooled,
        fit=fit,
        adev_lo=low,
        adev_hi=high,
        white=white,
        white_ci=_interval(white, fit.term_edf(0)),
        bias_instability=floor / factor,
        bias_instability_ci=(floor_low / factor, floor_high / factor),
        minimum_tau_s=float(pooled.taus_s[at]),
        minimum_adev=float(pooled.adev[at]),
        rate_random_walk=math.sqrt(3.0 * fit.walk) if reached else None,
    )


def _per_hour(per_sqrt_s: float) -> float:
    """A rate noise given per sqrt(second) of deg/h as per sqrt(hour): deg/sqrt(h) for ARW
    (N deg/h * sqrt(s) / 60), deg/h/sqrt(h) for rate random walk (K deg/h / sqrt(s) * 60)."""
    return per_sqrt_s / math.sqrt(SECONDS_PER_HOUR)


def channel_document(name: str, result: ChannelAllan) -> dict[str, Any]:
    """The channel's object in characterization.json (units in the key names)."""
    pooled, fit = result.pooled, result.fit
    document: dict[str, Any] = {
        "taus_s": pooled.taus_s.tolist(),
        "adev": pooled.adev.tolist(),
        "adev_lo": result.adev_lo.tolist(),
        "adev_hi": result.adev_hi.tolist(),
        "n_terms": pooled.n_terms.tolist(),
        "edf": fit.edf.tolist(),
        "records": len(pooled.record_lengths),
        "fit": {"white": fit.white, "flicker": fit.flicker, "walk": fit.walk},
        "minimum": {"tau_s": result.minimum_tau_s, "adev": result.minimum_adev},
    }
    if name in GYROS:
        walk = result.rate_random_walk
        document |= {
            "arw_dpsh": _per_hour(result.white),
            "arw_ci_dpsh": [_per_hour(v) for v in result.white_ci],
            "bias_instability_dph": result.bias_instability,
            "bias_instability_ci_dph": list(result.bias_instability_ci),
            "rrw_dphph": None if walk is None else walk * math.sqrt(SECONDS_PER_HOUR),
        }
    else:
        document |= {
            "white_noise_g": result.white,
            "white_noise_ci_g": list(result.white_ci),
            "bias_instability_g": result.bias_instability,
            "bias_instability_ci_g": list(result.bias_instability_ci),
        }
    return document


def characterize_channels(
    positions: Sequence[Sequence[Mapping[str, float]]],
) -> dict[str, dict[str, Any]]:
    """Every channel's document from the records (each a list of ICD sample dicts)."""
    documents = {}
    for name, field in CHANNELS.items():
        records = [np.array([sample[field] for sample in record]) for record in positions]
        documents[name] = channel_document(name, channel_allan(records))
    return documents


def azimuth_floor(
    channels: Mapping[str, Mapping[str, Any]], sample_s: float, latitude_deg: float
) -> dict[str, Any]:
    """The azimuth 1-sigma at level the gyros' measured noise predicts for a measurement of
    `sample_s` per position: the ARW term ARW / (We cos(lat) sqrt(2 sample_s)) of the model,
    and the bias instability's, from the change of the flicker between the two windows
    (`sensor_noise.drift_change_sigma_dph`, half of it in each half-difference)."""
    arw = math.sqrt(np.mean([channels[g]["arw_dpsh"] ** 2 for g in GYROS]))
    bias = math.sqrt(np.mean([channels[g]["bias_instability_dph"] ** 2 for g in GYROS]))
    arw_deg = float(model.noise_floor_deg(latitude_deg, arw, 2 * sample_s))
    drift_dph = drift_change_sigma_dph(sample_s, INDEXING_S, bias_instability=bias) / 2
    per_rate = math.degrees(1.0) / (model.EARTH_RATE_DPH * math.cos(math.radians(latitude_deg)))
    bias_deg = drift_dph * per_rate
    return {
        "sample_s": sample_s,
        "latitude_deg": latitude_deg,
        "arw_deg": arw_deg,
        "bias_instability_deg": bias_deg,
        "total_deg": math.hypot(arw_deg, bias_deg),
    }
