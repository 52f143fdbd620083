"""The in-memory instruments against truths of their own: geometry at level, the scripted
faults at the call they name."""

from __future__ import annotations

import pytest

from bench.fakes import FakeNorthFinder, FakeRateTable, Fault, UnitConfig
from bench.instruments import PortReopened, UnitRebooted
from tests.procedure.harness import SITE_LATITUDE_DEG

NOISE_FREE = {"arw_dpsh": 0.0, "accel_noise_g": 0.0}


def _wrapped(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("heading", [0.0, 90.0, 200.0, 359.0])
def test_a_level_unit_reads_heading_plus_offsets_plus_its_mounting_error(heading: float):
    # At level the case azimuth is the table's plus the north and slot offsets (ICD part B),
    # and a mounting error the stored calibration does not undo turns the sensor frame about
    # the vertical: the DSP's azimuth is off by exactly that much (float32 aside).
    table = FakeRateTable()
    config = UnitConfig(azimuth_bias_deg=0.25, **NOISE_FREE)
    unit = FakeNorthFinder(
        table, SITE_LATITUDE_DEG, config, north_offset_deg=10.0, slot_offset_deg=20.0
    )
    unit.power_on(SITE_LATITUDE_DEG)
    table.move_to(heading)
    result = unit.measure(50_000).result
    assert "VALID" in result["flags"]
    assert _wrapped(result["azimuth_deg"] - (heading + 30.0)) == pytest.approx(0.25, abs=1e-4)
    assert abs(result["pitch_deg"]) < 1e-4 and abs(result["roll_deg"]) < 1e-4


def test_scripted_faults_happen_at_the_call_they_name_and_once():
    table = FakeRateTable()
    faults = (Fault("measure", 2, "lost"), Fault("measure", 4, "reboot"))
    unit = FakeNorthFinder(table, SITE_LATITUDE_DEG, UnitConfig(faults=faults))
    unit.power_on(SITE_LATITUDE_DEG)
    boot = unit.boot_id
    unit.measure(10_000)
    with pytest.raises(PortReopened):
        unit.measure(10_000)
    unit.measure(10_000)
    with pytest.raises(UnitRebooted) as rebooted:
        unit.measure(10_000)
    assert rebooted.value.boot_id != boot
    assert unit.boot_id == boot  # the bench's settings were made in the old boot
    unit.reestablish(SITE_LATITUDE_DEG, "FAKE-0001")
    assert unit.boot_id == rebooted.value.boot_id
    assert "VALID" in unit.measure(10_000).result["flags"]
