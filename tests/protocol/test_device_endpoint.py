"""The unit's side of A.2/A.6: replays, self-answered NAKs, ignored frames, its own SEQ."""

import struct

import pytest
from icd_part_a import build_message, golden_vectors, icd_frame, same_values

from protocol.device import DeviceEndpoint
from protocol.messages import (
    Empty,
    GetStatus,
    Hello,
    Latitude,
    NakCode,
    SetLatitude,
    StateChange,
    Status,
)

GOLDEN = {v["name"]: v for v in golden_vectors()}
STATE = StateChange(3, 100, 60000)


def endpoint() -> tuple[DeviceEndpoint, list[bytes]]:
    written: list[bytes] = []
    return DeviceEndpoint(written.append), written


def seq_ref(raw: bytes) -> tuple[int, int]:
    return struct.unpack_from("<HH", raw, 6)


def test_reply_to_the_icd_example_command_is_the_icd_example_reply():
    unit, written = endpoint()
    for _ in range(6):  # the unit's SEQ 1..6 went to earlier events
        unit.event(STATE)
    [command] = unit.feed(bytes.fromhex(GOLDEN["set_latitude_31_2_seq2"]["hex"]), now=0.0)
    assert command.message == SetLatitude(31.2)
    unit.reply(command, Latitude(31.2))
    assert written[-1].hex() == GOLDEN["latitude_reply_seq7_ref2"]["hex"]


def test_unknown_msg_id_is_naked_by_the_endpoint_as_in_the_icd_example():
    unit, written = endpoint()
    for _ in range(7):
        unit.event(STATE)
    assert unit.feed(icd_frame(0x00, 0x0042, 3, 0, b""), now=0.0) == []
    assert written[-1].hex() == GOLDEN["nak_unknown_msg_0x0042"]["hex"]


@pytest.mark.parametrize(
    "vector", [v for v in golden_vectors() if v["frame"]["flags"] == 0], ids=lambda v: v["name"]
)
def test_golden_commands_arrive_as_their_messages(vector):
    unit, written = endpoint()
    [command] = unit.feed(bytes.fromhex(vector["hex"]), now=0.0)
    expected = build_message(vector["message"]["type"], vector["message"]["fields"])
    assert same_values(command.message, expected)
    assert (command.frame.seq, written) == (vector["frame"]["seq"], [])


def test_a_retransmission_gets_the_same_reply_bytes_and_is_not_executed_again():
    unit, written = endpoint()
    request = icd_frame(0x00, 0x0007, 40, 0, b"")
    [command] = unit.feed(request, now=0.0)
    unit.reply(command, Status(3, 0, 0, 1, 2, 3, 4.0, 5.0, 0))
    assert unit.feed(request, now=0.1) == []
    assert unit.feed(request, now=0.2) == []
    assert len(written) == 3 and written[0] == written[1] == written[2]
    assert seq_ref(written[0]) == (1, 40)
    assert unit.replays == 2
    unit.event(STATE)
    assert seq_ref(written[-1]) == (2, 0)  # the replays used no SEQ of their own


def test_same_seq_with_other_bytes_is_a_new_command():
    unit, _ = endpoint()
    [first] = unit.feed(icd_frame(0x00, 0x0004, 9, 0, struct.pack("<d", 10.0)), now=0.0)
    unit.reply(first, Latitude(10.0))
    [second] = unit.feed(icd_frame(0x00, 0x0004, 9, 0, struct.pack("<d", 20.0)), now=0.1)
    assert second.message == SetLatitude(20.0)


def test_a_naked_command_is_replayed_with_its_nak():
    unit, written = endpoint()
    request = icd_frame(0x00, 0x0006, 5, 0, struct.pack("<I", 0))
    [command] = unit.feed(request, now=0.0)
    unit.nak(command, NakCode.BUSY)
    unit.feed(request, now=0.1)
    assert written[0] == written[1]
    assert written[0] == icd_frame(0x01, 0x007F, 1, 5, struct.pack("<HHH", 6, 0x0101, 0))


def test_a_short_payload_is_naked_bad_length_and_remembered():
    unit, written = endpoint()
    request = icd_frame(0x00, 0x0004, 11, 0, b"\x00\x01\x02")
    assert unit.feed(request, now=0.0) == []
    unit.feed(request, now=0.1)
    assert len(written) == 2 and written[0] == written[1]
    msg_id, code = struct.unpack_from("<HH", written[0], 14)
    assert (struct.unpack_from("<H", written[0], 4)[0], msg_id, code) == (0x007F, 0x0004, 2)
    assert seq_ref(written[0]) == (1, 11)


def test_a_longer_payload_is_accepted():
    unit, _ = endpoint()
    [command] = unit.feed(icd_frame(0x00, 0x0004, 1, 0, struct.pack("<d", 5.5) + b"new"), now=0)
    assert command.message == SetLatitude(5.5)


def test_replies_events_and_seq_0_commands_are_ignored():
    unit, written = endpoint()
    for frame in (
        icd_frame(0x01, 0x0007, 3, 3, b""),
        icd_frame(0x02, 0x0082, 4, 0, b"\x03\x00\x00\x00\x00\x00"),
        icd_frame(0x00, 0x0007, 0, 0, b""),
    ):
        assert unit.feed(frame, now=0.0) == []
    assert (written, unit.ignored_frames) == ([], 3)


def test_a_retransmission_before_the_reply_is_answered_when_the_reply_is_given():
    unit, written = endpoint()
    request = icd_frame(0x00, 0x0007, 8, 0, b"")
    [command] = unit.feed(request, now=0.0)
    assert unit.feed(request, now=0.1) == []
    assert written == []
    unit.reply(command, Status(3, 0, 0, 1, 2, 3, 4.0, 5.0, 0))
    assert len(written) == 2 and written[0] == written[1]


def test_reboot_restarts_seq_and_forgets_the_last_reply():
    unit, written = endpoint()
    request = icd_frame(0x00, 0x0002, 21, 0, b"")
    [command] = unit.feed(request, now=0.0)
    unit.event(STATE)
    unit.reply(command, Empty())
    unit.reboot()
    unit.event(Hello(7, "NF-1", "1.0", 1))
    assert seq_ref(written[1]) == (2, 21)
    assert seq_ref(written[2]) == (1, 0)
    assert len(unit.feed(request, now=0.1)) == 1  # no replay memory after a reboot


def test_the_wrong_reply_type_or_a_non_event_is_refused():
    unit, _ = endpoint()
    [command] = unit.feed(icd_frame(0x00, 0x0007, 1, 0, b""), now=0.0)
    with pytest.raises(TypeError):
        unit.reply(command, Latitude(1.0))
    with pytest.raises(TypeError):
        unit.event(GetStatus())


def test_poll_answers_a_command_held_behind_a_stale_partial_frame():
    """A.2 on the unit's timer: the command after a header claiming LEN 1000 is taken once
    that header is 50 ms plus its transfer time old, at the endpoint's baud rate."""
    written: list[bytes] = []
    unit = DeviceEndpoint(written.append, baudrate=9600)
    forged = icd_frame(0x00, 0x0001, 40, 0, bytes(1000))[:14]
    assert unit.feed(forged + icd_frame(0x00, 0x0007, 41, 0, b""), now=0.0) == []
    patience = 0.050 + (18 + 1000) * 10 / 9600
    assert unit.stale_at == pytest.approx(patience, abs=1e-12)
    assert unit.poll(patience - 0.001) == []
    (command,) = unit.poll(patience + 0.001)
    assert isinstance(command.message, GetStatus) and command.frame.seq == 41
    assert unit.stale_at is None and unit.decoder.counters.timeouts == 1
