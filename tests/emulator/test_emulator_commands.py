"""Commands, replies and NAKs of ICD A.3 and the rules of A.2 and A.6, over the pty."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct
import time
import zlib

import pytest
from emulator_helpers import (
    emulator,
    is_a,
    make_profile,
    raw_port,
    ready_link,
    state_events,
    wait_event,
    wait_ready,
    wait_result,
)

from protocol.frame import Frame
from protocol.link import Link, LinkTimeout, NakError
from protocol.messages import (
    Abort,
    Cal,
    GetCal,
    GetInfo,
    GetLatitude,
    GetRaw,
    GetResult,
    GetSamples,
    GetStatus,
    Hello,
    Measure,
    NakCode,
    Reset,
    ResultFlags,
    SelfTest,
    SelfTestReport,
    SetCal,
    SetLatitude,
    State,
    StateChange,
)

SCALE = 3000.0
# ICD A.7: GET_INFO with SEQ 1.
GET_INFO_SEQ_1 = bytes.fromhex("a55a010001000100000000000f8c64328ea0")


def _nak(link: Link, command: object) -> tuple[NakCode, int]:
    with pytest.raises(NakError) as refusal:
        link.request(command)
    return refusal.value.nak.code, refusal.value.nak.detail


@pytest.fixture(scope="module")
def unit():
    """One quiet unit shared by the tests that leave it READY as they found it."""
    with emulator(make_profile(dial_latitude_deg=31.0), time_scale=SCALE) as emu:
        yield emu


@pytest.fixture
def link(unit):
    with ready_link(unit) as opened:
        yield opened


def wait_until_ready(emu) -> None:
    """A raw port must be the pty's only reader: check READY with a link, then close it."""
    with ready_link(emu):
        pass


def _measure(link: Link, sample_ms: int = 1000):
    cursor = link.event_cursor()
    exchange = link.exchange(Measure(sample_ms))
    return exchange, wait_result(link, cursor, exchange.seq)


def test_icd_example_get_info_is_answered(unit) -> None:
    wait_until_ready(unit)
    with raw_port(unit.unit_ports[0]) as port:
        port.send(GET_INFO_SEQ_1)
        (reply,) = port.replies()
    assert (reply.msg_id, reply.ref, reply.flags) == (0x0001, 1, 0x01)
    serial, _, version, _, caps, _ = struct.unpack("<16s16sBBHI", reply.payload)
    assert serial.rstrip(b"\0") == b"NF-TEST" and version == 1 and caps == 0x02


def test_measurement_events_carry_the_measure_seq(link: Link) -> None:
    cursor = link.event_cursor()
    exchange, result = _measure(link, 2000)
    assert exchange.reply.accepted == 1
    # Two windows and the 6 s indexing, plus a computing time under 1 s.
    assert 10_000 <= exchange.reply.expected_ms < 11_000
    records = link.events_since(cursor)
    assert exchange.frame.seq < records[0].frame.seq  # the reply comes before the events
    states = state_events(records)
    assert states == [
        (State.SAMPLING_A, exchange.seq),
        (State.INDEXING, exchange.seq),
        (State.SAMPLING_B, exchange.seq),
        (State.COMPUTING, exchange.seq),
        (State.READY, exchange.seq),
    ]
    event = result.message
    assert event.flags & ResultFlags.VALID and not event.flags & ResultFlags.AUTO
    assert 0.0 <= event.azimuth_deg < 360.0 and event.latitude_deg == 31.0
    assert 10_000 <= event.duration_ms < 11_000
    assert dataclasses.astuple(link.request(GetResult())) == dataclasses.astuple(event)


def test_busy_during_a_measurement(link: Link) -> None:
    cursor = link.event_cursor()
    ref = link.exchange(Measure(20_000)).seq  # 46.5 s: 15 ms of wall time
    for command in (Measure(1000), SelfTest(), SetLatitude(10.0), SetCal(0.0, 0.0)):
        assert _nak(link, command)[0] == NakCode.BUSY
    status = link.request(GetStatus())
    assert status.state in (State.SAMPLING_A, State.INDEXING, State.SAMPLING_B)
    assert status.idle_ms == 0 and 0 <= status.progress_pct <= 100
    wait_result(link, cursor, ref)


def test_abort_ends_the_measurement_with_an_aborted_result(link: Link) -> None:
    cursor = link.event_cursor()
    ref = link.exchange(Measure(600_000)).seq
    wait_event(link, is_a(StateChange, state=State.SAMPLING_A), cursor)
    link.request(Abort())
    event = wait_result(link, cursor, ref).message
    assert event.flags & ResultFlags.ABORTED and not event.flags & ResultFlags.VALID
    assert math.isnan(event.azimuth_deg)
    assert link.request(GetStatus()).state == State.READY
    assert _nak(link, GetRaw(event.result_id))[0] == NakCode.NO_RESULT


def test_abort_with_nothing_running_does_nothing(link: Link) -> None:
    cursor = link.event_cursor()
    link.request(Abort())
    time.sleep(0.02)
    assert link.events_since(cursor) == []


def test_parameter_ranges(link: Link) -> None:
    assert _nak(link, Measure(999)) == (NakCode.PARAM_RANGE, 0)
    assert _nak(link, Measure(600_001)) == (NakCode.PARAM_RANGE, 0)
    assert _nak(link, SetLatitude(80.5)) == (NakCode.PARAM_RANGE, 0)
    assert _nak(link, SetLatitude(math.nan)) == (NakCode.PARAM_RANGE, 0)
    assert link.request(SetLatitude(-80.0)).latitude_deg == -80.0
    assert _nak(link, SetCal(1.01, 0.0)) == (NakCode.PARAM_RANGE, 0)
    assert _nak(link, SetCal(0.0, -5.5)) == (NakCode.PARAM_RANGE, 1)
    assert _nak(link, SetCal(math.nan, 0.0)) == (NakCode.PARAM_RANGE, 0)
    assert link.request(SetCal(1.0, -5.0)).eta_deg == 1.0
    link.request(SetCal(0.0, 0.0))
    link.request(SetLatitude(31.0))


def test_calibration_crc_and_non_volatile_memory(link: Link) -> None:
    reply = link.request(SetCal(0.25, -1.5))
    assert reply == Cal(0.25, -1.5, zlib.crc32(struct.pack("<dd", 0.25, -1.5)))
    cursor = link.event_cursor()
    link.request(Reset())
    wait_event(link, is_a(StateChange, state=State.READY), cursor)
    assert link.request(GetCal()) == reply
    _, result = _measure(link)
    assert result.message.flags & ResultFlags.CAL_APPLIED
    link.request(SetCal(0.0, 0.0))
    _, result = _measure(link)
    assert not result.message.flags & ResultFlags.CAL_APPLIED


def test_get_samples_rules(link: Link) -> None:
    _, result = _measure(link, 3900)  # floor(3900 / 1000) = 3 samples per position
    result_id = result.message.result_id
    raw = link.request(GetRaw(0))
    assert raw.result_id == result_id and [p.samples for p in raw.positions] == [3, 3]
    for position in (0, 1):
        got = link.request(GetSamples(result_id, position, 0, 60))
        assert (got.count, len(got.samples)) == (3, 3)
        mean = [sum(getattr(s, f) for s in got.samples) / 3 for f in ("gx_dph", "ax_g")]
        assert mean == pytest.approx(
            [raw.positions[position].gx_dph, raw.positions[position].ax_g], rel=1e-6, abs=1e-9
        )
    tail = link.request(GetSamples(result_id, 1, 2, 5))
    assert (tail.offset, tail.count) == (2, 1)
    assert _nak(link, GetSamples(result_id, 2, 0, 1)) == (NakCode.PARAM_RANGE, 1)
    assert _nak(link, GetSamples(result_id, 0, 3, 1)) == (NakCode.PARAM_RANGE, 2)
    assert _nak(link, GetSamples(result_id, 0, 0, 61)) == (NakCode.PARAM_RANGE, 3)
    assert _nak(link, GetSamples(result_id + 100, 0, 0, 1))[0] == NakCode.NO_RESULT
    assert _nak(link, GetRaw(result_id + 100))[0] == NakCode.NO_RESULT


def test_commanded_self_test(link: Link) -> None:
    cursor = link.event_cursor()
    exchange = link.exchange(SelfTest())
    assert exchange.reply.accepted == 1 and exchange.reply.expected_ms > 0
    report = wait_event(link, is_a(SelfTestReport), cursor)
    assert report.frame.ref == exchange.seq and report.message.passed == 1
    wait_event(link, is_a(StateChange, state=State.READY), report.index)
    states = state_events(link.events_since(cursor))
    assert states == [(State.SELF_TEST, exchange.seq), (State.READY, exchange.seq)]


def test_retransmission_gets_the_same_reply_without_a_second_execution(unit) -> None:
    wait_until_ready(unit)
    with raw_port(unit.unit_ports[0]) as port:
        measure = port.send_frame(Frame(0, 0x0006, 4242, 0, struct.pack("<I", 1000)))
        (first,) = port.replies()
        port.send(measure)
        (again,) = port.replies()
        assert again == first and first.msg_id == 0x0006  # accepted, not NAK BUSY
        # A NAKed command is remembered too.
        nak = port.send_frame(Frame(0, 0x0004, 4243, 0, struct.pack("<d", 99.0)))
        (refused,) = port.replies()
        port.send(nak)
        assert port.replies() == [refused] and refused.msg_id == 0x007F
        time.sleep(0.02)  # let the measurement finish


def test_frames_a_unit_ignores_or_refuses(unit) -> None:
    wait_until_ready(unit)
    with raw_port(unit.unit_ports[0]) as port:
        port.send_frame(Frame(0, 0x0001, 0, 0, b""))  # SEQ 0
        port.send_frame(Frame(0x01, 0x0001, 77, 0, b""))  # RESP set
        port.send_frame(Frame(0x02, 0x0001, 78, 0, b""))  # EVENT set
        assert port.replies(wait_s=0.1) == []
        port.send_frame(Frame(0, 0x0042, 79, 0, b""))
        (unknown,) = port.replies()
        assert unknown.msg_id == 0x007F and unknown.ref == 79
        assert struct.unpack_from("<HHH", unknown.payload) == (0x0042, NakCode.UNKNOWN_MSG, 0)
        port.send_frame(Frame(0, 0x0004, 80, 0, b"\0\0\0\0"))  # SET_LATITUDE needs 8 bytes
        (short,) = port.replies()
        assert struct.unpack_from("<HHH", short.payload)[:2] == (0x0004, NakCode.BAD_LENGTH)
        port.send_frame(Frame(0, 0x0005, 81, 0, b"extra bytes"))  # longer: accepted
        (longer,) = port.replies()
        assert longer.msg_id == 0x0005 and len(longer.payload) == struct.calcsize("<dB")


def test_no_result_before_the_first_measurement() -> None:
    with emulator(time_scale=SCALE) as emu, ready_link(emu) as link:
        assert _nak(link, GetResult())[0] == NakCode.NO_RESULT
        assert _nak(link, GetRaw(0))[0] == NakCode.NO_RESULT
        assert not link.request(GetStatus()).flags & 0x02


def test_memory_fault_fails_calibration_writes() -> None:
    profile = make_profile(calibration={"eta_deg": 0.1}, faults={"cal_write_fails": True})
    with emulator(profile, time_scale=SCALE) as emu, ready_link(emu) as link:
        assert _nak(link, SetCal(0.3, 0.0))[0] == NakCode.CAL_WRITE_FAILED
        assert link.request(GetCal()).eta_deg == 0.1
        assert link.request(GetStatus()).last_error == NakCode.CAL_WRITE_FAILED


def test_unit_without_samples_capability() -> None:
    profile = make_profile(capabilities={"samples": False})
    with emulator(profile, time_scale=SCALE) as emu, ready_link(emu) as link:
        assert not link.request(GetInfo()).capabilities & 0x02
        _, result = _measure(link)
        request = GetSamples(result.message.result_id, 0, 0, 1)
        assert _nak(link, request)[0] == NakCode.UNKNOWN_MSG


def test_spontaneous_reboot_after_n_commands() -> None:
    profile = make_profile(faults={"reboot_after_commands": 12})
    with emulator(profile, time_scale=SCALE) as emu, ready_link(emu) as link:
        # ready_link's polling has used some of the 12; count from a fresh boot instead.
        cursor = link.event_cursor()
        link.request(Reset())
        hello = wait_event(link, is_a(Hello), cursor)
        wait_event(link, is_a(StateChange, state=State.READY), cursor)
        answered = [link.request(GetInfo()).boot_id for _ in range(12)]
        assert answered == [hello.message.boot_id] * 12
        again = wait_event(link, is_a(Hello), hello.index + 1)
        assert again.message.boot_id != hello.message.boot_id


def test_line_faults_corrupt_and_drop() -> None:
    noisy = make_profile(faults={"tx_bit_error_rate": 0.02})
    deaf = make_profile(serial="NF-DEAF", faults={"rx_drop_rate": 1.0})
    with emulator(noisy, deaf, time_scale=SCALE) as emu:
        time.sleep(0.05)
        with Link(emu.unit_ports[0]) as link:
            for _ in range(5):
                with contextlib.suppress(LinkTimeout, NakError):
                    link.request(GetStatus(), timeout_s=0.02, retries=0)
            decoder = link.counters().decoder
            assert decoder.header_crc_errors + decoder.payload_crc_errors + decoder.invalid_headers
        with Link(emu.unit_ports[1]) as link, pytest.raises(LinkTimeout):
            link.request(GetLatitude(), timeout_s=0.05, retries=1)


def test_a_chosen_reboot_after_the_nth_command_of_a_boot() -> None:
    # Boot 1 is the power-up, boot 2 the RESET below: its third GET_STATUS is its last.
    profile = make_profile(
        faults={"reboots": [{"boot": 2, "after_command": "GET_STATUS", "nth": 3}]}
    )
    with emulator(profile, time_scale=SCALE) as emu, ready_link(emu) as link:
        for _ in range(5):
            link.request(GetStatus())  # boot 1's own count is not boot 2's
        cursor = link.event_cursor()
        link.request(Reset())
        hello = wait_event(link, is_a(Hello), cursor)
        answered = [link.request(GetStatus()).boot_id for _ in range(3)]
        assert answered == [hello.message.boot_id] * 3
        again = wait_event(link, is_a(Hello), hello.index + 1)
        assert again.message.boot_id != hello.message.boot_id
        wait_ready(link)
        assert {link.request(GetStatus()).boot_id for _ in range(4)} == {again.message.boot_id}
        assert emu.units[0].boots == 3
