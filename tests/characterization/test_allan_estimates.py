"""The noise read off the Allan deviation against the emulator's known noise parameters.

The records are the emulator's physics for the good profile (bench.emulator.physics, as the
emulated unit makes its samples) in the shipped characterisation plan's layout: 8
measurements of 600 s per position. Seeds are fixed; the scatter over seeds is measured by
the Monte Carlo of benchmarks/characterization_perf.py (reports/perf/characterization.json).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from emulated_records import emulated_records

from bench import characterization as ch
from bench import sensor_noise
from bench.emulator.profile import load_profile

UNITS = Path(__file__).resolve().parents[2] / "fixtures" / "units"
GOOD = load_profile(UNITS / "good.toml")


@pytest.fixture(scope="module")
def good_channels() -> dict:
    return ch.characterize_channels(emulated_records(GOOD, measurements=8, sample_s=600, seed=1))


@pytest.mark.parametrize("gyro", ["gyro_x", "gyro_y"])
def test_gyro_arw_within_5_percent_and_bias_instability_within_25(good_channels, gyro):
    channel = good_channels[gyro]
    assert channel["arw_dpsh"] == pytest.approx(GOOD.sensor.arw_dpsh, rel=0.05)
    low, high = channel["arw_ci_dpsh"]
    assert low < channel["arw_dpsh"] < high
    assert channel["bias_instability_dph"] == pytest.approx(
        GOOD.sensor.bias_instability_dph, rel=0.25
    )
    # The profile's rate random walk stays below the flicker floor within 600 s.
    assert channel["rrw_dphph"] is None


@pytest.mark.parametrize("accel", ["accel_x", "accel_y"])
def test_accelerometer_white_noise_within_5_percent(good_channels, accel):
    channel = good_channels[accel]
    assert channel["white_noise_g"] == pytest.approx(GOOD.sensor.accel_noise_g, rel=0.05)
    assert channel["bias_instability_g"] == pytest.approx(
        GOOD.sensor.accel_bias_instability_g, rel=0.25
    )


def test_pooled_adev_follows_the_models_allan_variance(good_channels):
    """Every pooled point within 3.5 sigma (its chi-square interval) of the profile's
    model: white noise, the Gauss-Markov sum's exact Allan variance and the walk."""
    channel = good_channels["gyro_x"]
    taus = np.array(channel["taus_s"])
    model = sensor_noise.allan_variance(
        taus,
        white_sigma=GOOD.sensor.arw_dpsh * 60.0,
        bias_instability=GOOD.sensor.bias_instability_dph,
        rrw_per_sqrt_s=sensor_noise.rrw_per_sqrt_s(GOOD.sensor.rrw_dphph),
    )
    relative = np.array(channel["adev"]) ** 2 / model - 1.0
    sd = np.sqrt(2.0 / np.array(channel["edf"]))
    assert np.all(np.abs(relative) < 3.5 * sd)


def test_emulated_flicker_is_flat_at_0664_b_over_the_read_off_range():
    taus = 2.0 ** np.arange(5, 12)
    adev = np.sqrt(sensor_noise.bias_instability_allan_variance(taus, 1.0))
    assert adev == pytest.approx(sensor_noise.BIAS_INSTABILITY_FACTOR, rel=0.015)


def test_rate_random_walk_is_read_off_when_the_record_reaches_it():
    walker = GOOD.model_copy(update={"sensor": GOOD.sensor.model_copy(update={"rrw_dphph": 1.0})})
    channels = ch.characterize_channels(emulated_records(walker, 8, 600, seed=2))
    for gyro in ch.GYROS:
        assert channels[gyro]["rrw_dphph"] == pytest.approx(1.0, rel=0.3)


def test_twice_the_arw_is_read_as_twice():
    noisy = GOOD.model_copy(
        update={"sensor": GOOD.sensor.model_copy(update={"arw_dpsh": 2 * GOOD.sensor.arw_dpsh})}
    )
    channels = ch.characterize_channels(emulated_records(noisy, 2, 600, seed=3))
    for gyro in ch.GYROS:
        assert channels[gyro]["arw_dpsh"] == pytest.approx(2 * GOOD.sensor.arw_dpsh, rel=0.05)
