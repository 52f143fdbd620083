"""Property tests of the receiver: chunking, garbage, corruption, corrupted lengths (A.2)."""

import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from icd_part_a import icd_frame

from protocol.frame import Frame, FrameDecoder

PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Mostly short payloads, now and then one near the 1024-byte limit.
payloads = st.integers(0, 7).flatmap(
    lambda k: st.binary(min_size=1000, max_size=1024) if k == 0 else st.binary(max_size=48)
)
flags = st.sampled_from([0x00, 0x01, 0x02, 0x41, 0x82, 0xC0])


@st.composite
def frame_lists(draw, min_size=1, max_size=8):
    """Distinct frames: SEQ is the position in the list + 1, so each output is identifiable."""
    count = draw(st.integers(min_size, max_size))
    return [
        Frame(
            draw(flags),
            draw(st.integers(0, 0xFFFF)),
            index + 1,
            draw(st.integers(0, 0xFFFF)),
            draw(payloads),
        )
        for index in range(count)
    ]


def wire(frame: Frame) -> bytes:
    return icd_frame(frame.flags, frame.msg_id, frame.seq, frame.ref, frame.payload)


# Garbage that looks like the start of something: SYNC halves, SYNC + VER, cut frames. A cut
# frame keeps at most its header and payload: cut inside its CRC, the next random piece could
# supply the missing byte and make it a valid frame, which the decoder rightly accepts.
garbage_pieces = st.one_of(
    st.binary(max_size=10),
    st.sampled_from([b"\xa5", b"\x5a", b"\xa5\x5a", b"\xa5\x5a\x01", b"\xa5\x5a\x01\x01\x07"]),
    st.builds(
        lambda length, cut: icd_frame(0x01, 0x0007, 9, 9, bytes(length))[: min(cut, 14 + length)],
        st.integers(0, 40),
        st.integers(1, 30),
    ),
)
garbage = st.lists(garbage_pieces, max_size=4).map(b"".join)


def decode_in_chunks(stream: bytes, sizes: list[int]) -> tuple[list[Frame], FrameDecoder]:
    decoder = FrameDecoder()
    frames, offset, turn = [], 0, 0
    while offset < len(stream):
        size = sizes[turn % len(sizes)] if sizes else len(stream)
        frames += decoder.feed(stream[offset : offset + size], now=0.0)
        offset += size
        turn += 1
    return frames + decoder.flush(), decoder


def accounted(stream: bytes, frames: list[Frame], decoder: FrameDecoder) -> bool:
    """Every byte fed is in an accepted frame or counted as discarded."""
    used = sum(18 + len(f.payload) for f in frames)
    return used + decoder.counters.discarded_bytes + decoder.buffered == len(stream)


@PROPERTY
@given(
    frame_lists(),
    st.lists(garbage, min_size=9, max_size=9),
    st.lists(st.integers(1, 97), min_size=1, max_size=6),
)
def test_decoding_does_not_depend_on_chunking(frames, gaps, sizes):
    stream = b"".join(gap + wire(f) for gap, f in zip(gaps, frames, strict=False)) + gaps[-1]
    whole, whole_decoder = decode_in_chunks(stream, [])
    bytewise, bytewise_decoder = decode_in_chunks(stream, [1])
    split, split_decoder = decode_in_chunks(stream, sizes)
    assert whole == frames
    assert bytewise == whole
    assert split == whole
    assert bytewise_decoder.counters == whole_decoder.counters == split_decoder.counters
    assert accounted(stream, whole, whole_decoder)


damage = st.one_of(
    st.just(("intact", 0)),
    st.tuples(st.just("flip"), st.integers(0, 8 * 1042)),
    st.tuples(st.just("drop"), st.integers(0, 1042)),
    st.tuples(st.just("cut"), st.integers(1, 1042)),
)


def damaged(raw: bytes, how: tuple[str, int]) -> bytes:
    kind, where = how
    if kind == "flip":
        bit = where % (8 * len(raw))
        out = bytearray(raw)
        out[bit // 8] ^= 1 << bit % 8
        return bytes(out)
    if kind == "drop":
        index = where % len(raw)
        return raw[:index] + raw[index + 1 :]
    if kind == "cut":
        return raw[: where % len(raw)]
    return raw


@PROPERTY
@given(
    frame_lists(max_size=10),
    st.lists(damage, min_size=10, max_size=10),
    st.lists(garbage, min_size=11, max_size=11),
    st.lists(st.integers(1, 200), min_size=1, max_size=4),
)
def test_damage_gives_no_false_frame_and_loses_no_intact_one(frames, damages, gaps, sizes):
    stream = b"".join(
        gap + damaged(wire(f), how) for gap, f, how in zip(gaps, frames, damages, strict=False)
    )
    stream += gaps[-1]
    out, decoder = decode_in_chunks(stream, sizes)
    # No false accept: every output is a frame that was sent, each at most once, in order.
    seqs = [f.seq for f in out]
    assert seqs == sorted(set(seqs))
    assert all(1 <= f.seq <= len(frames) and f == frames[f.seq - 1] for f in out)
    intact = [f for f, (kind, _) in zip(frames, damages, strict=False) if kind == "intact"]
    assert set(intact) <= set(out)
    assert accounted(stream, out, decoder)


@PROPERTY
@given(frame_lists(min_size=2), st.data())
def test_a_corrupted_len_does_not_hide_the_frames_after_it(frames, data):
    victim = data.draw(st.integers(0, len(frames) - 2))
    huge = data.draw(st.integers(len(frames[victim].payload) + 1, 0xFFFF))
    raws = [bytearray(wire(f)) for f in frames]
    raws[victim][10:12] = struct.pack("<H", huge)  # HCRC left as it was
    decoder = FrameDecoder()
    out = decoder.feed(b"".join(raws), now=0.0)  # no flush: nothing may be waiting
    assert out == frames[:victim] + frames[victim + 1 :]


@PROPERTY
@given(frame_lists(), st.integers(0, 1024), st.integers(0, 30))
def test_a_header_that_passes_hcrc_with_a_wrong_len_only_delays_the_frames_after_it(
    frames, length, cut
):
    forged = icd_frame(0x01, 0x0009, 77, 3, bytes(length))[: 14 + min(cut, length)]
    decoder = FrameDecoder(baudrate=115200)
    out = decoder.feed(forged + b"".join(wire(f) for f in frames), now=0.0)
    out += decoder.feed(b"", now=1.0)  # longer than any frame's patience at 115200 baud
    # The bytes behind the forged header either released it (payload CRC error) or it timed out.
    assert out == frames
    assert decoder.counters.payload_crc_errors + decoder.counters.timeouts == 1
