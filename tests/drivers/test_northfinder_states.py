"""The driver's state rules (ICD A.3, A.5, A.6) against a unit in memory that can race it.

The truth is the fake unit's log of every command with the state it arrived in, and the ICD's
rules for each state: SET_LATITUDE in BOOT, SPIN_UP or READY, never during a measurement;
MEASURE in READY only. The end-to-end sweep over ptys is tests/reliability/test_reboot_sweep.
"""

from __future__ import annotations

import pytest

from bench.drivers.northfinder import LATITUDE_STATES, NorthFinder
from bench.instruments import UnitRebooted
from protocol import messages as m
from tests.drivers.fake_unit import (
    INDEXING_S,
    READY_S,
    SAMPLE_S,
    SPIN_UP_S,
    FakeUnitLink,
)

LATITUDE = 31.2
SERIAL = "NF-FAKE"
AUTOMATIC_END_S = READY_S + 2 * SAMPLE_S + INDEXING_S
MEASURING = {m.State.SAMPLING_A, m.State.INDEXING, m.State.SAMPLING_B, m.State.COMPUTING}


def ready_driver(unit: FakeUnitLink) -> NorthFinder:
    """A driver that met the unit after its first boot's automatic measurement."""
    driver = NorthFinder(unit, time_scale=1.0)  # type: ignore[arg-type]
    driver.identify()
    unit.run_until(AUTOMATIC_END_S + 1)
    assert driver.recover(LATITUDE) is None
    return driver


def interrupted(unit: FakeUnitLink, driver: NorthFinder) -> float:
    """A measurement the unit's reboot cuts short; when the table stood still since."""
    still_since = unit.t
    unit.reboot_at(unit.t + 5)
    with pytest.raises(UnitRebooted) as rebooted:
        driver.measure(20_000)
    assert rebooted.value.boot_id == unit.boot_ids[-1]
    return still_since


def assert_commands_fit_their_states(unit: FakeUnitLink) -> None:
    for sent in unit.sent:
        if sent.name == "SetLatitude":
            assert sent.state in LATITUDE_STATES, sent
        if sent.name == "Measure":
            assert sent.state == m.State.READY, sent
    assert not unit.refused_not_now()


def after(unit: FakeUnitLink, boot: int) -> list[str]:
    """The commands sent since the unit's boot number `boot` began (1 is the first)."""
    return [s.name for s in unit.sent if s.at >= unit.boot_started[boot - 1]]


def test_after_a_reboot_the_latitude_goes_in_while_it_boots_and_the_automatic_result_is_kept():
    unit = FakeUnitLink()
    driver = ready_driver(unit)
    still_since = interrupted(unit, driver)
    kept = driver.reestablish(LATITUDE, SERIAL, automatic="wait", still_since=still_since)
    assert kept is not None
    assert "AUTO" in kept.result["flags"] and kept.result["latitude_deg"] == LATITUDE
    assert kept.raw is not None and kept.calibration is not None
    latitude = [s for s in unit.sent if s.name == "SetLatitude"][-1]
    assert latitude.state in (m.State.BOOT, m.State.SPIN_UP)
    assert "Measure" not in after(unit, 2) and "Abort" not in after(unit, 2)
    assert driver.boot_id == unit.boot_ids[-1]
    assert_commands_fit_their_states(unit)


def test_with_abort_the_automatic_measurement_is_aborted_and_measure_follows():
    unit = FakeUnitLink()
    driver = ready_driver(unit)
    interrupted(unit, driver)
    assert driver.reestablish(LATITUDE, SERIAL, automatic="abort") is None
    aborts = [s for s in unit.sent if s.name == "Abort"]
    assert [s.state for s in aborts] == [m.State.SAMPLING_A]
    outcome = driver.measure(20_000)
    assert "AUTO" not in outcome.result["flags"] and outcome.result["latitude_deg"] == LATITUDE
    assert_commands_fit_their_states(unit)


@pytest.mark.parametrize("table", ["moved", "still"])
def test_an_automatic_result_is_not_kept_unless_the_table_stood_still_and_the_latitude_was_set(
    table,
):
    unit = FakeUnitLink()
    driver = ready_driver(unit)
    still_since = interrupted(unit, driver)
    if table == "still":
        # The bench comes back only once the automatic measurement runs: too late for the
        # latitude, which must wait for READY; the result used the panel dial's.
        unit.run_until(unit.t + READY_S + 10)
    else:
        still_since = None
    assert driver.reestablish(LATITUDE, SERIAL, automatic="wait", still_since=still_since) is None
    assert unit.state == m.State.READY
    assert_commands_fit_their_states(unit)


@pytest.mark.parametrize("automatic", ["wait", "abort"])
def test_ready_before_the_automatic_measurement_is_not_taken_for_ready(automatic):
    unit = FakeUnitLink(ready_gap_s=5.0)  # READY for 5 s, then the automatic measurement
    driver = ready_driver(unit)
    still_since = interrupted(unit, driver)
    kept = driver.reestablish(LATITUDE, SERIAL, automatic=automatic, still_since=still_since)
    # The automatic measurement was waited for (and kept) or aborted, not raced by MEASURE.
    assert (kept is not None) == (automatic == "wait")
    assert after(unit, 2).count("Abort") == (automatic == "abort")
    driver.measure(20_000)
    assert_commands_fit_their_states(unit)


@pytest.mark.parametrize("command", ["measure", "set_latitude"])
def test_busy_from_a_measurement_that_began_just_then_is_waited_out_and_sent_again(command):
    # READY at 60 s for 0.02 s: the command, sent at 59.99 s, arrives after the unit began its
    # automatic measurement (one round trip is 0.05 s).
    unit = FakeUnitLink(ready_gap_s=0.02)
    driver = NorthFinder(unit, time_scale=1.0)  # type: ignore[arg-type]
    driver.identify()
    unit.run_until(READY_S - 0.01)
    if command == "measure":
        outcome = driver.measure(20_000)
        assert "AUTO" not in outcome.result["flags"]
    else:
        assert driver.set_latitude(LATITUDE) == LATITUDE
    (refused,) = unit.refused_not_now()
    assert (refused.answer, refused.state) == ("NAK BUSY", m.State.SAMPLING_A)
    retried = [s for s in unit.sent if s.name == refused.name][-1]
    assert retried.state == m.State.READY and retried.at >= AUTOMATIC_END_S


def test_not_ready_from_a_unit_whose_hello_was_lost_is_a_reboot():
    unit = FakeUnitLink()
    driver = ready_driver(unit)
    unit.lose_hellos = True
    unit.reboot_at(unit.t + 1)
    unit.run_until(unit.t + SPIN_UP_S)  # the unit spins up; the bench never heard its HELLO
    with pytest.raises(UnitRebooted) as rebooted:
        driver.measure(20_000)
    assert rebooted.value.boot_id == unit.boot_ids[-1]
    assert [s.answer for s in unit.sent if s.name == "Measure"][-1] == "NAK NOT_READY"


@pytest.mark.parametrize("uptime_s", [SPIN_UP_S + 20, READY_S, READY_S + 40])
def test_a_reboot_while_the_unit_is_re_established_is_a_reboot_too(uptime_s):
    unit = FakeUnitLink()
    driver = ready_driver(unit)
    still_since = interrupted(unit, driver)
    second_boot_at = unit.events[-1].received_at  # the interrupted measurement's HELLO
    unit.reboot_at(second_boot_at + uptime_s)
    with pytest.raises(UnitRebooted) as rebooted:
        driver.reestablish(LATITUDE, SERIAL, automatic="wait", still_since=still_since)
    assert rebooted.value.boot_id == unit.boot_ids[-1] == driver.link.boot_id
    kept = driver.reestablish(LATITUDE, SERIAL, automatic="wait", still_since=still_since)
    assert kept is not None and kept.result["latitude_deg"] == LATITUDE
    assert_commands_fit_their_states(unit)


def test_a_reboot_during_the_power_on_is_a_reboot():
    unit = FakeUnitLink()
    driver = NorthFinder(unit, time_scale=1.0)  # type: ignore[arg-type]
    unit.run_until(AUTOMATIC_END_S + 1)
    unit.reboot_at(unit.t + 30)  # the RESET's boot begins at once: this is in its SPIN_UP
    with pytest.raises(UnitRebooted) as rebooted:
        driver.power_on(LATITUDE)
    assert rebooted.value.boot_id == unit.boot_ids[-1]
    assert len(unit.boot_ids) == 3
