"""Unit profiles: the shipped fixtures load, and bad files name file, key and value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench import model, sensor_noise
from bench.emulator.profile import UnitProfile, load_profile
from bench.errors import BadInput
from protocol.messages import SelfTestFaults

UNITS = Path(__file__).resolve().parents[2] / "fixtures" / "units"
LATITUDE = 31.2
PLAN_AZIMUTH_RMS_DEG = 0.1


@pytest.mark.parametrize("name", ["good", "drifty", "bad-index", "selftest-fail"])
def test_fixtures_load(name: str) -> None:
    profile = load_profile(UNITS / f"{name}.toml")
    assert profile.serial.isascii() and len(profile.serial) <= 16


def test_defaults_are_the_icd_timings() -> None:
    timing = UnitProfile().timing
    assert timing.hello_s <= 0.5 and timing.spin_up_s == 10.0
    assert timing.self_test_report_s <= 60.0 and timing.ready_s == 60.0
    assert timing.sample_ms == 50_000 and timing.indexing_s == 6.0
    assert timing.computing_s < 1.0 and timing.idle_power_off_s == 30 * 60
    first_north = timing.ready_s + 2 * timing.sample_ms / 1000 + timing.indexing_s
    assert first_north + timing.computing_s <= 180.0


def _azimuth_sigma(profile: UnitProfile) -> float:
    """Level-case azimuth 1-sigma from the reference model's error terms: the ARW noise
    floor, the random drift change (eps = -d/2 on each axis) and the change of the bias
    instability's flicker between the two windows (half of it in each half-difference)."""
    sensor, timing = profile.sensor, profile.timing
    sample_s = timing.sample_ms / 1000
    noise = model.noise_floor_deg(LATITUDE, sensor.arw_dpsh, 2 * sample_s)
    per_rate = np.degrees(1.0) / (model.EARTH_RATE_DPH * np.cos(np.radians(LATITUDE)))
    change_dph = sensor_noise.drift_change_sigma_dph(
        sample_s,
        timing.indexing_s,
        sensor.drift_change_sigma_dph,
        sensor.bias_instability_dph,
        sensor_noise.rrw_per_sqrt_s(sensor.rrw_dphph),
    )
    return float(np.sqrt(noise**2 + (change_dph / 2 * per_rate) ** 2))


def test_good_passes_and_drifty_fails_the_rms_limit() -> None:
    assert _azimuth_sigma(load_profile(UNITS / "good.toml")) < PLAN_AZIMUTH_RMS_DEG / 2
    assert 0.2 <= _azimuth_sigma(load_profile(UNITS / "drifty.toml")) <= 0.3


def test_bad_index_is_uncalibrated_by_about_015_deg() -> None:
    profile = load_profile(UNITS / "bad-index.toml")
    residual = profile.sensor.eta_deg - profile.calibration.eta_deg
    # ICD part C: an uncompensated index error moves the azimuth by eta / 2 at level.
    assert 0.14 <= residual / 2 <= 0.16
    assert abs(profile.sensor.mu_deg) <= 0.05


def test_selftest_fail_has_a_fault_bit() -> None:
    faults = load_profile(UNITS / "selftest-fail.toml").faults
    assert faults.fault_bits() == SelfTestFaults.REBALANCE


def test_memory_fault_refuses_calibration_writes() -> None:
    assert UnitProfile.model_validate(
        {"faults": {"self_test_faults": ["MEMORY"]}}
    ).faults.cal_write_refused()
    assert not UnitProfile().faults.cal_write_refused()


@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("[sensor]\narw = 0.1\n", "sensor.arw", "0.1"),
        ('[faults]\nself_test_faults = ["WOBBLE"]\n', "faults.self_test_faults", "WOBBLE"),
        ("[timing]\nsample_ms = 999\n", "timing.sample_ms", "999"),
        ("[faults]\nrx_drop_rate = 1.5\n", "faults.rx_drop_rate", "1.5"),
        ('serial = "NF-0001-SERIAL-TOO-LONG"\n', "serial", "NF-0001-SERIAL-TOO-LONG"),
        ("[calibration]\neta_deg = 2.0\n", "calibration.eta_deg", "2.0"),
        ("[timing]\nspin_up_s = 70.0\n", "timing", "70.0"),
        ("[faults]\nreboots = [{ boot = 0, at_uptime_s = 5 }]\n", "faults.reboots.0.boot", "0"),
        (
            '[faults]\nreboots = [{ boot = 2, after_command = "MAKE_TEA" }]\n',
            "faults.reboots.0.after_command",
            "MAKE_TEA",
        ),
        (
            "[faults]\nreboots = [{ boot = 2, at_uptime_s = 5, nth = 2 }, { boot = 3 }]\n",
            "faults.reboots.1",
            "boot",
        ),
        ("baudrate = 0\n", "baudrate", "0"),
    ],
)
def test_bad_profile_names_file_key_and_value(
    tmp_path: Path, text: str, key: str, value: str
) -> None:
    path = tmp_path / "unit.toml"
    path.write_text(text)
    with pytest.raises(BadInput) as caught:
        load_profile(path)
    message = str(caught.value)
    assert str(path) in message and key in message and value in message
    assert "\n" not in message
