"""The calibration's noise inputs against the emulator's noise model (seeded Monte Carlos).

The truth is the emulator's own: the profile's white noise gives the sigma of a position mean
exactly (sample sigma / sqrt(n)); where the profile has slow noise, the sigma a position
mean has as the half-differences see it, sqrt(2 Var((x0 - x1) / 2)), is measured over many
emulated measurements (bench.emulator.physics, the emulator's sample and slow-noise code).
Each claim is made with the standard error of its Monte Carlo.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bench import model
from bench.calibration_noise import (
    MuTypeB,
    pooled_sample_sigmas,
    position_mean_sigmas,
)
from bench.emulator import physics
from bench.emulator.profile import load_profile
from protocol.messages import SENSOR_CHANNELS

UNITS = Path(__file__).resolve().parents[2] / "fixtures" / "units"
ORIENTATIONS = 12  # the calibration plan's
LATITUDE = 31.2
CASE_DEG = (30.0, 10.0, 0.0)  # a still case attitude: azimuth, pitch, roll


def emulated_calibrations(profile_name: str, samples: int, runs: int, seed: int):
    """`runs` calibrations of ORIENTATIONS measurements each, as the emulator samples them
    (white noise and the profile's slow noise through both windows), the fixed drift change
    left out. Returns each run's records (sample_std and count per position, as the
    sequencer keeps them) and every measurement's half-difference (measurement x channel)."""
    profile = load_profile(UNITS / f"{profile_name}.toml")
    params = profile.unit_params(float(samples))
    rng = np.random.default_rng(seed)
    case = tuple(np.full(samples, angle) for angle in CASE_DEG)  # one attitude per sample
    runs_records, half_differences = [], []
    for _ in range(runs):
        records = []
        for _ in range(ORIENTATIONS):
            slow = physics.slow_noise(profile, rng)
            starts = (0.0, samples + profile.timing.indexing_s)
            positions = []
            for index, start in enumerate(starts):
                instants = physics.sample_instants(start, samples)
                noise = slow.at(instants) if slow.active else None
                positions.append(
                    physics.simulate_position(index, case, LATITUDE, params, 25.0, rng, noise)
                )
            records.append(
                {
                    "raw": [
                        {
                            "samples": p.count,
                            "sample_std": dict(
                                zip(SENSOR_CHANNELS, p.samples.std(axis=0, ddof=1), strict=True)
                            ),
                        }
                        for p in positions
                    ]
                }
            )
            half_differences.append((np.array(positions[0].means()) - positions[1].means()) / 2)
        runs_records.append(records)
    return profile, runs_records, np.array(half_differences)


def positions_of(records) -> list:
    return [position for record in records for position in record["raw"]]


def median_sigmas(records, samples: int) -> np.ndarray:
    """The former estimate: the median over positions of std / sqrt(n)."""
    spreads = [[p["sample_std"][c] for c in SENSOR_CHANNELS] for r in records for p in r["raw"]]
    return np.median(np.array(spreads), axis=0) / math.sqrt(samples)


def pooled_mean_sigmas(records, samples: int) -> np.ndarray:
    pooled = pooled_sample_sigmas(positions_of(records))
    assert pooled is not None
    return np.array([getattr(pooled, c) for c in SENSOR_CHANNELS]) / math.sqrt(samples)


def mean_and_error(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return values.mean(axis=0), values.std(axis=0, ddof=1) / math.sqrt(len(values))


def test_median_understates_white_noise_and_the_pooled_sigma_does_not():
    samples = 10  # the e2e tests' short plan, where the median's bias is largest
    profile, runs, _ = emulated_calibrations("bad-index", samples, runs=200, seed=7)
    params = profile.unit_params(float(samples))
    gyro, accel = float(model.gyro_mean_sigma_dph(params)), float(model.accel_mean_sigma_g(params))
    truth = np.array([gyro, gyro, accel, accel])
    median, median_se = mean_and_error(np.array([median_sigmas(r, samples) for r in runs]))
    pooled, pooled_se = mean_and_error(np.array([pooled_mean_sigmas(r, samples) for r in runs]))
    # The median of a chi variable with 9 degrees of freedom lies 1/(3 * 9) = 3.7 % under
    # sigma: many standard errors low on every channel.
    assert np.all((truth - median) / median_se > 6), (median / truth, median_se / truth)
    assert np.all(median / truth == pytest.approx(1 - 1 / 27, abs=0.01))
    # The pooled one is within 3 of its standard errors of the truth, and its own bias
    # (about 1 / (4 * 216 dof) = 0.1 %) is far below them.
    assert np.all(np.abs(pooled - truth) < 3 * pooled_se), (pooled / truth, pooled_se / truth)


def test_the_spread_cannot_see_the_slow_noise_and_the_stated_term_carries_it():
    samples = 50  # the shipped calibration plan's
    profile, runs, half_differences = emulated_calibrations("good", samples, runs=30, seed=11)
    n = len(half_differences)
    # What a position mean's sigma really is, as the half-differences see it; the relative
    # standard error of a sigma from n draws is 1 / sqrt(2 (n - 1)).
    seen = np.sqrt(2.0 * half_differences.var(axis=0, ddof=1))
    seen_se = seen / math.sqrt(2.0 * (n - 1))
    pooled, pooled_se = mean_and_error(np.array([pooled_mean_sigmas(r, samples) for r in runs]))
    # The spread shows the white noise (and the slow noise's fastest part): about half.
    assert np.all(pooled + 3 * pooled_se < 0.6 * (seen - 3 * seen_se)), pooled / seen
    # With the profile's slow noise stated, each position mean carries the right sigma.
    sensor = profile.sensor
    slow = model.UnitSpec(
        bias_instability_dph=sensor.bias_instability_dph,
        rrw_dphph=sensor.rrw_dphph,
        accel_bias_instability_g=sensor.accel_bias_instability_g,
    )
    pooled_sample = pooled_sample_sigmas(positions_of([r for run in runs for r in run]))
    assert pooled_sample is not None
    carried = position_mean_sigmas(pooled_sample, samples, slow)
    carried = np.array([getattr(carried, c) for c in SENSOR_CHANNELS])
    assert np.all(np.abs(carried - seen) < 3 * seen_se), (carried / seen, seen_se / seen)


def test_pooling_weights_each_position_by_its_degrees_of_freedom():
    records = [
        {"raw": [{"samples": 5, "sample_std": dict.fromkeys(SENSOR_CHANNELS, 1.0)}] * 2},
        {"raw": [{"samples": 21, "sample_std": dict.fromkeys(SENSOR_CHANNELS, 2.0)}] * 2},
        {"raw": [{"samples": 21}] * 2},  # a unit that kept no samples here: not pooled
    ]
    pooled = pooled_sample_sigmas(positions_of(records))
    # (2 * 4 * 1 + 2 * 20 * 4) / (2 * 4 + 2 * 20) = 168 / 48
    assert pooled is not None and pooled.gx_dph == pytest.approx(math.sqrt(168 / 48))
    assert pooled_sample_sigmas(positions_of(records[2:])) is None


def test_mu_type_b_terms():
    type_b = MuTypeB.of(0.002, [0.0, 135.0, 315.0])
    # ICD part B's 0.001 deg band as a rectangular distribution: 0.001 / sqrt(3).
    assert type_b.read_back_band_deg == pytest.approx(5.7735e-4, rel=1e-4)
    # float32 between 256 and 512 has 24 significant bits: a step of 2^(8 - 23) deg.
    assert type_b.read_back_resolution_deg == pytest.approx(2.0**-15 / math.sqrt(12))
    assert type_b.combined_deg == pytest.approx(math.sqrt(0.002**2 + 1e-6 / 3 + 2.0**-30 / 12))
    document = type_b.uncertainty(0.003)
    assert document["combined_deg"] == pytest.approx(math.hypot(0.003, type_b.combined_deg))
    assert type_b.uncertainty(None)["combined_deg"] is None
