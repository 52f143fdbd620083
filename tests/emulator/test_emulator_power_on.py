"""ICD A.5 and the boot rules of A.2/A.6, through the pty and the dut_power coil only."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from emulator_helpers import (
    booted,
    emulator,
    is_a,
    make_profile,
    ready_link,
    state_events,
    table_client,
    wait_event,
    wait_result,
)
from pymodbus.client import ModbusSerialClient, ModbusTcpClient

from protocol.link import EventRecord, Link, LinkTimeout, NakError
from protocol.messages import (
    GetInfo,
    GetLatitude,
    GetStatus,
    Hello,
    LatitudeSource,
    Measure,
    NakCode,
    PowerOff,
    Reset,
    ResultEvent,
    ResultFlags,
    SelfTestReport,
    SetLatitude,
    Shutdown,
    ShutdownReason,
    State,
    StateChange,
    StatusFlags,
)

TOLERANCE = 0.05  # the timings hold within 5 %
# Each interval is read from two events' arrival on the host, whose scheduling latency the
# time scale multiplies: 5 % of the 6 s index turn at time scale 100 is 3 ms of wall time,
# less than a shared machine guarantees. This much wall time is allowed beside the 5 %.
HOST_LATENCY_S = 0.005


def _near(measured: float, nominal: float, scale: float = 100.0) -> bool:
    return abs(measured - nominal) <= TOLERANCE * nominal + HOST_LATENCY_S * scale


def test_power_on_sequence_follows_a5_at_time_scale_100() -> None:
    scale = 100.0
    with booted(make_profile(capabilities={"auto_measure": True}), time_scale=scale) as run:
        result = wait_result(run.link, 0, timeout_s=5.0)
        records = run.link.events_since(0)

    def instrument_s(record: EventRecord) -> float:
        return (record.received_at - run.powered_at) * scale

    hello = records[0]
    # At the latest end of the coil write the power was surely on: no later than that.
    assert isinstance(hello.message, Hello)
    assert (hello.received_at - run.write_done) * scale <= 0.5
    assert hello.frame.seq == 1  # the unit's SEQ restarts at 1 at every boot
    assert hello.message.protocol_version == 1 and hello.message.serial == "NF-TEST"
    assert all(r.frame.ref == 0 for r in records)  # nothing of the power-on was commanded
    assert [s for s, _ in state_events(records)] == [
        State.BOOT,
        State.SPIN_UP,
        State.READY,
        State.SAMPLING_A,
        State.INDEXING,
        State.SAMPLING_B,
        State.COMPUTING,
        State.READY,
    ]
    at: dict[str, float] = {}
    for record in records:
        state = getattr(record.message, "state", None)
        key = State(state).name if state is not None else type(record.message).__name__
        at.setdefault(key, instrument_s(record))
    assert _near(at["SPIN_UP"], 10.0)
    assert at["SelfTestReport"] <= 60.0 * (1 + TOLERANCE) and at["SelfTestReport"] <= at["READY"]
    assert _near(at["READY"], 60.0)
    assert _near(at["INDEXING"] - at["SAMPLING_A"], 50.0)  # the default sample time
    assert _near(at["SAMPLING_B"] - at["INDEXING"], 6.0)
    assert _near(at["COMPUTING"] - at["SAMPLING_B"], 50.0)
    assert instrument_s(result) <= 180.0
    report = next(r.message for r in records if isinstance(r.message, SelfTestReport))
    assert report.passed == 1 and report.faults == 0
    event = result.message
    assert event.flags & ResultFlags.AUTO and event.flags & ResultFlags.VALID
    # duration_ms counts from the start of SAMPLING_A (A.6), in instrument time.
    assert _near(event.duration_ms / 1000, instrument_s(result) - at["SAMPLING_A"])


def test_reset_draws_a_new_boot_id_and_loses_the_latitude() -> None:
    profile = make_profile(dial_latitude_deg=30.0)
    with emulator(profile, time_scale=1000) as emu, ready_link(emu) as link:
        link.request(SetLatitude(45.5))
        assert link.request(GetLatitude()).source == LatitudeSource.REMOTE
        assert link.request(GetStatus()).flags & StatusFlags.LATITUDE_REMOTE
        first = link.request(GetInfo()).boot_id
        cursor = link.event_cursor()
        link.request(Reset())
        hello = wait_event(link, is_a(Hello), cursor)
        assert hello.message.boot_id != first and hello.frame.seq == 1
        assert link.request(GetInfo()).boot_id == hello.message.boot_id
        assert link.request(GetStatus()).boot_id == hello.message.boot_id
        latitude = link.request(GetLatitude())
        assert (latitude.latitude_deg, latitude.source) == (30.0, LatitudeSource.PANEL_DIAL)
        assert not link.request(GetStatus()).flags & StatusFlags.LATITUDE_REMOTE


def test_power_cycle_through_the_coil_reboots_the_unit() -> None:
    with booted(time_scale=1000) as run:
        first = run.link.boot_id
        run.table.power(False)
        time.sleep(0.02)
        with pytest.raises(LinkTimeout):  # no power: silence
            run.link.request(GetInfo(), timeout_s=0.05, retries=0)
        cursor = run.link.event_cursor()
        run.table.power(True)
        hello = wait_event(run.link, is_a(Hello), cursor)
        assert hello.message.boot_id not in (first, None)


def test_a_chosen_reboot_at_an_uptime_of_one_boot() -> None:
    # The power-up's boot reboots at 30 s, in SPIN_UP; the boot after it runs to READY.
    scale = 100.0
    profile = make_profile(faults={"reboots": [{"boot": 1, "at_uptime_s": 30.0}]})
    with booted(profile, time_scale=scale) as run:
        first = wait_event(run.link, is_a(Hello), 0)
        second = wait_event(run.link, is_a(Hello), first.index + 1)
        ready = wait_event(run.link, is_a(StateChange, state=State.READY), second.index)
        earlier = run.link.events_since(0)[: second.index]
        states = [r.message.state for r in earlier if isinstance(r.message, StateChange)]
    assert second.message.boot_id != first.message.boot_id
    assert states[-1] == State.SPIN_UP and State.READY not in states
    # Both HELLOs come hello_s after their boot's start: 30 s apart.
    assert _near((second.received_at - first.received_at) * scale, 30.0)
    assert _near((ready.received_at - second.received_at) * scale, 60.0 - 0.2)


def _refused(link: Link, command: object) -> NakCode:
    with pytest.raises(NakError) as refusal:
        link.request(command)
    return refusal.value.nak.code


def test_boot_and_spin_up_take_the_latitude_but_refuse_to_measure() -> None:
    with booted(time_scale=100) as run:
        link = run.link
        assert link.request(GetStatus()).state == State.BOOT
        assert link.request(SetLatitude(-12.25)).latitude_deg == -12.25
        assert _refused(link, Measure(0)) == NakCode.NOT_READY
        wait_event(link, is_a(StateChange, state=State.SPIN_UP), 0)
        assert link.request(SetLatitude(33.0)).latitude_deg == 33.0
        assert _refused(link, Measure(0)) == NakCode.NOT_READY
        assert link.request(GetLatitude()).latitude_deg == 33.0


def test_result_ids_never_repeat_across_reboots() -> None:
    with emulator(time_scale=3000) as emu, ready_link(emu) as link:
        seen = []
        for _ in range(3):
            cursor = link.event_cursor()
            ref = link.exchange(Measure(1000)).seq
            seen.append(wait_result(link, cursor, ref).message.result_id)
            cursor = link.event_cursor()
            link.request(Reset())
            wait_event(link, is_a(StateChange, state=State.READY), cursor)
        assert len(set(seen)) == len(seen)


def test_idle_power_off_after_30_minutes() -> None:
    scale = 3000.0
    with booted(time_scale=scale) as run:
        link = run.link
        ready = wait_event(link, is_a(StateChange, state=State.READY), 0)
        time.sleep(900.0 / scale)  # half the idle time, then one command
        idle_s = link.request(GetStatus()).idle_ms / 1000
        touched = time.monotonic()
        assert _near(idle_s, (touched - ready.received_at) * scale, scale)
        assert link.request(GetStatus()).idle_ms < idle_s * 1000 / 10  # the command reset it
        shutdown = wait_event(link, is_a(Shutdown), ready.index, timeout_s=3.0)
        assert shutdown.message.reason == ShutdownReason.AUTOMATIC and shutdown.frame.ref == 0
        assert _near((shutdown.received_at - touched) * scale, 1800.0)
        with pytest.raises(LinkTimeout):  # silence until the power is cycled
            link.request(GetInfo(), timeout_s=0.05, retries=0)
        run.table.power(False)
        cursor = link.event_cursor()
        run.table.power(True)
        wait_event(link, is_a(Hello), cursor)


def test_power_off_command_shuts_down_with_reason_2() -> None:
    with emulator(time_scale=1000) as emu, ready_link(emu) as link:
        cursor = link.event_cursor()
        seq = link.exchange(PowerOff()).seq
        shutdown = wait_event(link, is_a(Shutdown), cursor)
        assert shutdown.message.reason == ShutdownReason.COMMANDED and shutdown.frame.ref == seq
        with pytest.raises(LinkTimeout):
            link.request(GetInfo(), timeout_s=0.05, retries=0)


def test_failed_self_test_skips_the_automatic_measurement() -> None:
    profile = make_profile(
        capabilities={"auto_measure": True}, faults={"self_test_faults": ["REBALANCE"]}
    )
    with booted(profile, time_scale=1000) as run:
        report = wait_event(run.link, is_a(SelfTestReport), 0).message
        assert report.passed == 0 and report.faults == 0x04  # b2 REBALANCE
        time.sleep(0.25)  # well past where an automatic result would have come
        assert not any(isinstance(r.message, ResultEvent) for r in run.link.events_since(0))
        status = run.link.request(GetStatus())
        assert status.state == State.READY
        assert status.flags & StatusFlags.FAULT and not status.flags & StatusFlags.SELF_TEST_PASSED
        assert _refused(run.link, Measure(1000)) == NakCode.SELF_TEST_FAILED


def test_a_link_opened_after_the_boot_finds_the_unit() -> None:
    with emulator(time_scale=1000) as emu:
        time.sleep(0.1)
        with Link(emu.unit_ports[0]) as link:
            assert link.request(GetInfo()).serial == "NF-TEST"


def test_one_coil_per_slot_powers_only_its_unit() -> None:
    """A map with a dut_power list: coil i powers slot i only (ICD part B)."""
    layout = Path(__file__).resolve().parents[2] / "fixtures" / "tables" / "azimuth-only.toml"
    profiles = [make_profile(serial="NF-A"), make_profile(serial="NF-B")]
    with (
        emulator(*profiles, time_scale=1000, table_map=layout) as emu,
        ready_link(emu, 0) as first,
        ready_link(emu, 1) as second,
    ):
        boot_ids = (first.boot_id, second.boot_id)
        host, port = emu.table_url.removeprefix("tcp://").split(":")
        client = ModbusTcpClient(host, port=int(port))
        assert client.connect()
        cursor = second.event_cursor()
        for on in (False, True):
            assert not client.write_coil(17, on, device_id=7).isError()  # slot 1's coil
        client.close()
        hello = wait_event(second, is_a(Hello), cursor)
        assert hello.message.boot_id != boot_ids[1]
        assert first.request(GetInfo()).boot_id == boot_ids[0]


def test_table_over_modbus_rtu_powers_the_unit() -> None:
    with emulator(time_scale=1000, table="rtu", power_on=False) as emu:
        assert emu.table_url.startswith("rtu://")
        path = emu.table_url.removeprefix("rtu://").split("?")[0]
        client = ModbusSerialClient(path, baudrate=115200, timeout=1)
        assert client.connect()
        with Link(emu.unit_ports[0]) as link:
            assert not client.write_coil(0, True, device_id=1).isError()
            client.close()
            assert wait_event(link, is_a(Hello), 0).message.serial == "NF-TEST"


def test_the_handle_reaches_the_table_for_an_emergency_stop() -> None:
    with emulator(time_scale=1000) as emu, table_client(emu) as table:
        emu.call(emu.table.inject_estop)
        status = table.status()
        assert status & 0x10 and status & 0x04  # ESTOP and FAULT (ICD part B)
