"""allantools, the library the characterisation stands on, against independent truths: the
closed form of white noise and the NBS14 1000-point reference data set (NIST SP 1065)."""

from __future__ import annotations

import math

import allantools
import numpy as np
import pytest
from scipy import stats

from bench.characterization import pooled_allan


def nbs14_1000() -> list[float]:
    """The NBS14 1000-point frequency data set: the Park-Miller generator
    n[i+1] = 16807 n[i] mod (2^31 - 1) from n[0] = 1234567890, scaled to [0, 1] (NIST SP 1065,
    "Handbook of Frequency Stability Analysis", section 12.2; allantools' own test data)."""
    n = [1234567890]
    for _ in range(999):
        n.append((16807 * n[-1]) % 2147483647)
    assert n[1:4] == [395529916, 1209410747, 633705974]  # as printed in the handbook
    return [value / 2147483647 for value in n]


def test_overlapping_adev_of_nbs14_matches_the_published_values():
    # NIST SP 1065 table 31 (Stable32): overlapping ADEV at tau = 1, 10, 100.
    published = [2.922319e-01, 9.159953e-02, 3.241343e-02]
    taus, devs, _, _ = allantools.oadev(nbs14_1000(), rate=1.0, data_type="freq", taus=[1, 10, 100])
    assert list(taus) == [1, 10, 100]
    assert devs == pytest.approx(published, rel=1e-6)


def test_white_noise_adev_is_n_over_root_tau_within_its_interval():
    """sigma(tau) = N / sqrt(tau) for white rate noise of N per 1 Hz sample; each pooled point
    lies inside its 99.7 % chi-square interval from Greenhall's degrees of freedom."""
    n_sigma, rng = 0.06, np.random.default_rng(15)
    records = [rng.standard_normal(600) * n_sigma + 15.0 * (-1) ** k for k in range(12)]
    pooled = pooled_allan(records)
    edf = pooled.edf([0] * pooled.taus_s.size)
    expected = n_sigma / np.sqrt(pooled.taus_s)
    for dev, truth, dof in zip(pooled.adev, expected, edf, strict=True):
        low = math.sqrt(dof * truth**2 / stats.chi2.ppf(0.9985, dof))
        high = math.sqrt(dof * truth**2 / stats.chi2.ppf(0.0015, dof))
        assert low < dev < high


def test_records_are_pooled_not_joined():
    """Each record's own mean goes (the sign of the earth rate flips with the index position):
    pooling gives the white-noise level, joining the records end to end would not."""
    rng = np.random.default_rng(3)
    records = [rng.standard_normal(300) * 0.05 + (10.0 if k % 2 else -10.0) for k in range(8)]
    pooled = pooled_allan(records)
    at_64 = float(pooled.adev[pooled.taus_s == 64.0][0])
    assert at_64 == pytest.approx(0.05 / 8.0, rel=0.2)
    _, joined, _, _ = allantools.oadev(np.concatenate(records), data_type="freq", taus=[64])
    assert joined[0] > 100 * at_64
    # Pooling weights each record's variance by its number of terms.
    lengths = [len(r) for r in records]
    assert pooled.record_lengths == tuple(lengths)
    assert pooled.n_terms[0] == sum(n - 1 for n in lengths)
