"""The A.1 encoder's limits and the A.2 receive rules, case by case, on hand-built bytes."""

import binascii
import struct

import pytest
from icd_part_a import icd_frame

from protocol.frame import Frame, FrameDecoder, encode_frame, next_seq

STATUS_REPLY = icd_frame(0x01, 0x0007, 5, 4, bytes(range(30)))
GET_INFO = icd_frame(0x00, 0x0001, 6, 0, b"")
EVENT = icd_frame(0x02, 0x0082, 7, 0, b"\x03\x64\x10\x27\x00\x00")


def as_frame(raw: bytes) -> Frame:
    flags, msg_id, seq, ref, length = struct.unpack_from("<BHHHH", raw, 3)
    return Frame(flags, msg_id, seq, ref, raw[14 : 14 + length])


def with_header(raw: bytes, offset: int, value: bytes, fix_hcrc: bool) -> bytes:
    """`raw` with header bytes replaced; the HCRC recomputed by hand if asked."""
    out = bytearray(raw)
    out[offset : offset + len(value)] = value
    if fix_hcrc:
        out[12:14] = struct.pack("<H", binascii.crc_hqx(bytes(out[2:12]), 0xFFFF))
    return bytes(out)


def test_seq_counts_1_to_65535_then_wraps_to_1_never_0():
    assert next_seq(0) == 1
    assert next_seq(1) == 2
    assert next_seq(65534) == 65535
    assert next_seq(65535) == 1


@pytest.mark.parametrize(
    "frame",
    [
        Frame(0x03, 1, 1, 0),  # RESP and EVENT
        Frame(0x04, 1, 1, 0),  # reserved b2
        Frame(0x20, 1, 1, 0),  # reserved b5
        Frame(0x00, 1, 1, 0, bytes(1025)),
        Frame(0x00, 0x10000, 1, 0),
        Frame(0x00, 1, -1, 0),
    ],
)
def test_encoder_refuses_what_a1_calls_invalid(frame):
    with pytest.raises(ValueError):
        encode_frame(frame)


def test_encoder_keeps_the_ignored_flag_bits():
    raw = icd_frame(0xC1, 0x0007, 9, 3, b"")
    assert encode_frame(Frame(0xC1, 0x0007, 9, 3)) == raw
    assert FrameDecoder().feed(raw, now=0.0) == [Frame(0xC1, 0x0007, 9, 3)]


def test_largest_payload_passes():
    raw = icd_frame(0x01, 0x000E, 1, 1, bytes(range(256)) * 4)
    assert FrameDecoder().feed(raw, now=0.0) == [as_frame(raw)]


@pytest.mark.parametrize(
    ("offset", "value", "counter"),
    [
        (2, b"\x02", "invalid_headers"),  # VER
        (3, b"\x03", "invalid_headers"),  # RESP and EVENT
        (3, b"\x10", "invalid_headers"),  # reserved bit
        (10, struct.pack("<H", 1025), "invalid_headers"),  # LEN > 1024
    ],
)
def test_invalid_header_discards_one_sync_byte_even_with_a_matching_hcrc(offset, value, counter):
    bad = with_header(STATUS_REPLY, offset, value, fix_hcrc=True)
    decoder = FrameDecoder()
    assert decoder.feed(bad + GET_INFO, now=0.0) == [as_frame(GET_INFO)]
    counters = decoder.counters
    assert getattr(counters, counter) == 1
    assert counters.discarded_bytes == len(bad)
    assert counters.frames == 1


def test_header_crc_error_is_counted_and_the_next_frame_found():
    bad = bytearray(STATUS_REPLY)
    bad[6] ^= 0x01  # SEQ
    decoder = FrameDecoder()
    assert decoder.feed(bytes(bad) + GET_INFO, now=0.0) == [as_frame(GET_INFO)]
    assert decoder.counters.header_crc_errors == 1
    assert decoder.counters.discarded_bytes == len(bad)


def test_payload_crc_error_discards_only_the_first_sync_byte():
    """A frame hidden inside a failing frame's payload is found: only one byte was dropped."""
    inner = GET_INFO
    outer = bytearray(icd_frame(0x01, 0x0009, 3, 2, b"\x00" * 4 + inner + b"\x11" * 6))
    outer[-1] ^= 0xFF  # break its CRC only
    decoder = FrameDecoder()
    assert decoder.feed(bytes(outer) + EVENT, now=0.0) == [as_frame(inner), as_frame(EVENT)]
    counters = decoder.counters
    assert counters.payload_crc_errors == 1
    assert counters.discarded_bytes == len(outer) - len(inner)
    assert decoder.buffered == 0


def test_corrupted_len_does_not_make_the_receiver_wait():
    bad = with_header(STATUS_REPLY, 10, struct.pack("<H", 1000), fix_hcrc=False)
    decoder = FrameDecoder()
    frames = decoder.feed(bad + GET_INFO + EVENT, now=0.0)
    assert frames == [as_frame(GET_INFO), as_frame(EVENT)]
    assert decoder.counters.header_crc_errors == 1


def test_a_valid_header_with_a_huge_len_holds_the_frames_behind_only_until_it_is_stale():
    """A header passing HCRC must be waited for (A.2), but no longer than the timeout."""
    forged = with_header(STATUS_REPLY, 10, struct.pack("<H", 1000), fix_hcrc=True)[:14]
    decoder = FrameDecoder(baudrate=115200)
    assert decoder.feed(forged + GET_INFO + EVENT, now=0.0) == []
    patience = 0.050 + (18 + 1000) * 10 / 115200
    assert decoder.feed(b"", now=patience - 0.001) == []
    assert decoder.feed(b"", now=patience + 0.001) == [as_frame(GET_INFO), as_frame(EVENT)]
    assert decoder.counters.timeouts == 1
    assert decoder.counters.discarded_bytes == 14


@pytest.mark.parametrize("baudrate", [9600, 115200])
def test_poll_on_a_timer_drops_the_stale_header_and_finds_the_frame_behind(baudrate):
    """A unit's timer path: no bytes after the burst, only `poll(now)` at `stale_at`."""
    forged = with_header(STATUS_REPLY, 10, struct.pack("<H", 1000), fix_hcrc=True)[:14]
    decoder = FrameDecoder(baudrate=baudrate)
    assert decoder.stale_at is None
    assert decoder.feed(forged + GET_INFO, now=5.0) == []
    stale_at = 5.0 + 0.050 + (18 + 1000) * 10 / baudrate  # A.2, whole frame's time at 8N1
    assert decoder.stale_at == pytest.approx(stale_at, abs=1e-12)
    assert decoder.poll(stale_at - 1e-6) == [] and decoder.poll(stale_at) == []
    assert decoder.poll(stale_at + 1e-6) == [as_frame(GET_INFO)]
    counters = decoder.counters
    # One SYNC byte dropped, then the 13 header bytes before GET_INFO's SYNC.
    assert (counters.timeouts, counters.discarded_bytes, decoder.buffered) == (1, 14, 0)
    assert decoder.stale_at is None


def test_stale_at_moves_to_the_partial_frame_behind_a_dropped_one():
    forged = with_header(STATUS_REPLY, 10, struct.pack("<H", 1000), fix_hcrc=True)[:14]
    decoder = FrameDecoder(baudrate=115200)
    decoder.feed(forged, now=0.0)
    decoder.feed(GET_INFO[:5], now=0.1)
    first = decoder.stale_at
    assert decoder.poll(first + 1e-6) == []
    # GET_INFO's start is the head now; its header is not in, so the shortest frame's time.
    assert decoder.stale_at == pytest.approx(0.1 + 0.050 + 18 * 10 / 115200, abs=1e-12)
    assert decoder.feed(GET_INFO[5:], now=0.11) == [as_frame(GET_INFO)]


def test_a_valid_header_with_a_huge_len_is_released_by_the_bytes_behind_it():
    forged = with_header(STATUS_REPLY, 10, struct.pack("<H", 200), fix_hcrc=True)[:14]
    decoder = FrameDecoder()
    stream = forged + GET_INFO + EVENT + STATUS_REPLY * 8
    frames = decoder.feed(stream, now=0.0)
    assert frames == [as_frame(f) for f in [GET_INFO, EVENT] + [STATUS_REPLY] * 8]
    assert decoder.counters.payload_crc_errors == 1


@pytest.mark.parametrize("baudrate", [9600, 115200])
def test_stale_partial_frame_timeout_is_50_ms_plus_its_transfer_time(baudrate):
    frame = icd_frame(0x01, 0x0007, 5, 4, bytes(100))
    limit = 0.050 + (18 + 100) * 10 / baudrate  # the header is in: the whole frame's time
    for late, expected in ((-0.0005, [as_frame(frame)]), (0.0005, [])):
        decoder = FrameDecoder(baudrate=baudrate)
        decoder.feed(b"\x00" + frame[:20], now=10.0)
        assert decoder.feed(frame[20:], now=10.0 + limit + late) == expected
        assert decoder.counters.timeouts == (1 if late > 0 else 0)


def test_a_partial_header_waits_for_the_shortest_frames_time():
    limit = 0.050 + 18 * 10 / 9600
    for late, timeouts in ((-0.0005, 0), (0.0005, 1)):
        decoder = FrameDecoder(baudrate=9600)
        decoder.feed(GET_INFO[:5], now=0.0)
        frames = decoder.feed(GET_INFO[5:], now=limit + late)
        assert frames == ([] if timeouts else [as_frame(GET_INFO)])
        assert decoder.counters.timeouts == timeouts
        assert decoder.counters.discarded_bytes == (len(GET_INFO) if timeouts else 0)


def test_the_age_of_a_partial_frame_counts_from_the_chunk_with_its_sync():
    decoder = FrameDecoder()
    decoder.feed(b"\x01\x02\x03", now=0.0)
    decoder.feed(GET_INFO[:7], now=1.0)
    assert decoder.feed(GET_INFO[7:], now=1.04) == [as_frame(GET_INFO)]


def test_a_stale_partial_frame_is_dropped_before_a_new_frame_completes_it():
    decoder = FrameDecoder()
    decoder.feed(STATUS_REPLY[:30], now=0.0)
    # The rest of that frame never comes; a new frame arrives a second later.
    assert decoder.feed(GET_INFO, now=1.0) == [as_frame(GET_INFO)]
    assert decoder.counters.timeouts == 1
    assert decoder.counters.discarded_bytes == 30


def test_a_trailing_sync_half_is_held_and_the_rest_discarded():
    decoder = FrameDecoder()
    decoder.feed(b"\x10\x20\xa5", now=0.0)
    assert decoder.buffered == 1
    assert decoder.counters.discarded_bytes == 2
    assert decoder.feed(GET_INFO[1:], now=0.001) == [as_frame(GET_INFO)]


def test_flush_expires_what_is_left():
    decoder = FrameDecoder()
    decoder.feed(b"junk" + GET_INFO[:10], now=0.0)
    assert decoder.flush() == []
    counters = decoder.counters
    assert (counters.timeouts, counters.discarded_bytes, decoder.buffered) == (1, 14, 0)
