"""Every A.3 payload against the ICD's struct layouts: round trips, lengths, tolerance."""

import dataclasses
import json
import math
import re
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from icd_part_a import (
    FIXED_LAYOUTS,
    ICD_COMMANDS,
    ICD_EVENTS,
    ICD_NAK_ID,
    NAK_HEAD,
    RAW_POSITION,
    SAMPLE,
    SAMPLES_HEAD,
    same_values,
)

from protocol import messages
from protocol.frame import FLAG_EVENT, FLAG_RESP, Frame
from protocol.messages import (
    COMMANDS,
    EVENTS,
    MsgId,
    Nak,
    NakCode,
    PayloadTooShort,
    Raw,
    Samples,
    State,
    UnknownMessage,
    decode_message,
    message_fields,
)

ROUND_TRIP = settings(max_examples=60, deadline=None)

_ITEM = re.compile(r"(\d*)([a-zA-Z])")
_INTS = {"B": 8, "H": 16, "I": 32}


def values_for(layout: str) -> st.SearchStrategy[tuple]:
    """Any values a struct layout can carry; strings as the ASCII a unit may send (no NUL)."""
    items = []
    for count, code in _ITEM.findall(layout):
        if code == "s":
            alphabet = st.characters(min_codepoint=1, max_codepoint=127)
            items.append(st.text(alphabet, max_size=int(count)))
        elif code == "d":
            items.append(st.floats())
        elif code == "f":
            items.append(st.floats(width=32))
        else:
            items.append(st.integers(0, 2 ** _INTS[code] - 1))
    return st.tuples(*items)


def packed(layout: str, values: tuple) -> bytes:
    return struct.pack(layout, *(v.encode("ascii") if isinstance(v, str) else v for v in values))


def fields_of(message) -> tuple:
    return tuple(getattr(message, field.name) for field in dataclasses.fields(message))


def test_message_ids_and_classes_are_those_of_the_icd():
    assert {int(k): (k.name, req.__name__, rep.__name__) for k, (req, rep) in COMMANDS.items()} == {
        mid: (name, req, rep) for mid, (name, req, _, rep) in ICD_COMMANDS.items()
    }
    assert {int(k): (k.name, cls.__name__) for k, cls in EVENTS.items()} == {
        mid: (name, cls) for mid, (name, cls, _) in ICD_EVENTS.items()
    }
    assert MsgId.NAK == ICD_NAK_ID
    for msg_id, (request, _) in COMMANDS.items():
        assert msg_id == request.MSG_ID
    for msg_id, event in EVENTS.items():
        assert msg_id == event.MSG_ID


@pytest.mark.parametrize("name", sorted(FIXED_LAYOUTS))
@ROUND_TRIP
@given(data=st.data())
def test_fixed_layouts_encode_as_the_icd_struct_and_round_trip(name, data):
    layout = FIXED_LAYOUTS[name]
    values = data.draw(values_for(layout))
    cls = getattr(messages, name)
    message = cls(*values)  # the ICD's field order
    assert message.encode() == packed(layout, values)
    decoded = cls.decode(message.encode())
    assert same_values(fields_of(decoded), values)
    assert decoded.encode() == message.encode()


positions = values_for(RAW_POSITION).map(lambda v: messages.RawPosition(*v))
samples = values_for(SAMPLE).map(lambda v: messages.Sample(*v))


@ROUND_TRIP
@given(st.integers(0, 2**32 - 1), positions, positions)
def test_raw_is_result_id_then_both_positions(result_id, first, second):
    message = Raw(result_id, (first, second))
    expected = struct.pack("<I", result_id) + b"".join(
        struct.pack(RAW_POSITION, *fields_of(p)) for p in (first, second)
    )
    assert message.encode() == expected
    assert Raw.decode(expected).encode() == expected


@ROUND_TRIP
@given(values_for(SAMPLES_HEAD[:-1]), st.lists(samples, max_size=messages.SAMPLES_MAX), st.binary())
def test_samples_echo_the_request_then_count_samples(head, items, extra):
    message = Samples(*head, len(items), tuple(items))
    expected = struct.pack(SAMPLES_HEAD, *head, len(items)) + b"".join(
        struct.pack(SAMPLE, *fields_of(s)) for s in items
    )
    assert message.encode() == expected
    decoded = Samples.decode(expected + extra)
    assert decoded.count == len(items)
    assert decoded.encode() == expected


@ROUND_TRIP
@given(
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFF),
    st.text(max_size=16).filter(lambda t: len(t.encode()) <= 64),
)
def test_nak_is_three_words_then_utf8_text(msg_id, code, detail, text):
    message = Nak(msg_id, code, detail, text)
    expected = struct.pack(NAK_HEAD, msg_id, code, detail) + text.encode("utf-8")
    assert message.encode() == expected
    assert Nak.decode(expected) == message


def every_class_with_a_payload():
    classes = [getattr(messages, name) for name in FIXED_LAYOUTS]
    return [c for c in classes if struct.calcsize(FIXED_LAYOUTS[c.__name__]) > 0] + [
        Raw,
        Samples,
        Nak,
    ]


@pytest.mark.parametrize("cls", every_class_with_a_payload(), ids=lambda c: c.__name__)
def test_a_payload_shorter_than_the_layout_raises(cls):
    needed = {Raw: 4 + 2 * struct.calcsize(RAW_POSITION), Samples: 9, Nak: 6}.get(
        cls, struct.calcsize(FIXED_LAYOUTS.get(cls.__name__, "<"))
    )
    for length in range(needed):
        with pytest.raises(PayloadTooShort):
            cls.decode(bytes(length))
    cls.decode(bytes(needed) + b"\xee" * 7)  # longer: extra bytes ignored


def test_samples_shorter_than_its_own_count_raises():
    payload = struct.pack(SAMPLES_HEAD, 1, 0, 0, 3) + bytes(2 * 16)
    with pytest.raises(PayloadTooShort):
        Samples.decode(payload)


def test_strings_decode_tolerantly_and_encode_strictly():
    payload = struct.pack("<16s16sBBHI", b"NF\xff7", b"fw\x00x", 1, 0, 3, 9)
    info = messages.Info.decode(payload)
    assert info.serial == "NF\ufffd7"
    assert info.firmware == "fw\x00x"  # only trailing NULs are padding
    with pytest.raises(ValueError):
        messages.Info("x" * 17, "", 1, 0, 0, 0).encode()
    with pytest.raises(ValueError):
        messages.Info("serial\u00e9", "", 1, 0, 0, 0).encode()


def test_nak_text_is_at_most_64_bytes_and_garbage_is_replaced():
    payload = struct.pack(NAK_HEAD, 4, 3, 0) + b"\xc3(" + b"a" * 80
    nak = Nak.decode(payload)
    assert nak.text == "\ufffd(" + "a" * 62
    assert nak.code is NakCode.PARAM_RANGE
    with pytest.raises(ValueError):
        Nak(4, 3, 0, "\u00e9" * 33).encode()


def test_values_the_icd_does_not_name_are_kept_as_ints():
    status = messages.Status.decode(struct.pack("<BBHIIIdfH", 12, 0, 0x80, 0, 0, 0, 0, 0, 0))
    assert status.state == 12
    assert not isinstance(status.state, State)
    assert int(status.flags) == 0x80
    nak = Nak.decode(struct.pack(NAK_HEAD, 0x42, 0x0999, 0))
    assert (nak.msg_id, nak.code) == (0x42, 0x0999)


def test_decode_message_picks_the_class_by_kind_and_id():
    latitude = struct.pack("<d", 31.2)
    assert decode_message(Frame(0, 0x0004, 2, 0, latitude)) == messages.SetLatitude(31.2)
    assert decode_message(Frame(FLAG_RESP, 0x0004, 7, 2, latitude)) == messages.Latitude(31.2)
    assert isinstance(decode_message(Frame(FLAG_RESP, 0x007F, 1, 1, bytes(6))), Nak)
    shutdown = decode_message(Frame(FLAG_EVENT, 0x0085, 1, 0, b"\x02"))
    assert shutdown == messages.Shutdown(messages.ShutdownReason.COMMANDED)
    for unknown in (Frame(0, 0x0042, 1, 0), Frame(FLAG_EVENT, 0x0001, 1, 0)):
        with pytest.raises(UnknownMessage):
            decode_message(unknown)
    with pytest.raises(UnknownMessage):
        decode_message(Frame(0, 0x007F, 1, 0, bytes(6)))  # NAK is a reply, never a command


def test_message_fields_are_json_with_names_for_enums_and_flags():
    flags = messages.ResultFlags(0x49)
    result = messages.ResultEvent(5, math.nan, 1.0, -2.0, 31.2, 100, flags, math.inf)
    fields = message_fields(result)
    assert fields["azimuth_deg"] is None and fields["sigma_deg"] is None
    assert fields["flags"] == ["VALID", "ABORTED", "bit6"]
    raw = Raw(
        1, (messages.RawPosition(1, 2, 3, 4, 5, 6), messages.RawPosition(7, 8, 9, 10, 11, 12))
    )
    assert message_fields(raw)["positions"][1]["samples"] == 11
    status = messages.Status(3, 0, 0, 0, 0, 0, 0.0, 0.0, 0)
    assert message_fields(messages.Status.decode(status.encode()))["state"] == "READY"
    json.dumps(fields, allow_nan=False)
