"""Frames of the north finder's serial protocol (ICD A.1) and their streaming receiver (A.2).

The receiver is fed whatever the port delivers, in chunks of any size, and returns every
frame that passed both CRCs. It follows A.2 to the letter: on any failed check it discards
the first SYNC byte only and searches again from the next byte, so a corrupted header can
never swallow the good frames behind it. The search is `bytearray.find` and the checks are
C CRCs over memoryviews, so the Python work is per frame, not per byte.
"""

from __future__ import annotations

import binascii
import dataclasses
import math
import struct
import time
import zlib
from collections import deque
from dataclasses import dataclass

from protocol.crc import BytesLike, crc16_ccitt_false, crc32

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER_SIZE = 14  # SYNC, VER, FLAGS, MSG_ID, SEQ, REF, LEN, HCRC
CRC_SIZE = 4
MIN_FRAME_SIZE = HEADER_SIZE + CRC_SIZE
MAX_PAYLOAD = 1024

FLAG_RESP = 0x01
FLAG_EVENT = 0x02
FLAGS_RESERVED = 0x3C  # b2..b5 must be 0; b6..b7 are ignored (kept as received)

STALE_AFTER_S = 0.050  # A.2: a partial frame older than this plus its transfer time is dropped
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit

SEQ_MAX = 0xFFFF

# VER, FLAGS, MSG_ID, SEQ, REF, LEN: bytes 2..11, the part HCRC covers; HCRC follows.
_HEADER_FIELDS = struct.Struct("<BBHHHH")
_HEADER = struct.Struct("<BBHHHHH")
_HCRC = struct.Struct("<H")
_CRC = struct.Struct("<I")
_SYNC_FIRST = SYNC[0]


def next_seq(seq: int) -> int:
    """The SEQ after `seq` (0: nothing sent yet): 1..65535, then wraps to 1, never 0."""
    return seq % SEQ_MAX + 1


def flags_valid(flags: int) -> bool:
    """False for a reserved bit set or for RESP and EVENT both set (A.1)."""
    return not flags & FLAGS_RESERVED and flags & (FLAG_RESP | FLAG_EVENT) != (
        FLAG_RESP | FLAG_EVENT
    )


def transfer_time_s(size: int, baudrate: int) -> float:
    """Seconds that `size` bytes take on the wire at `baudrate`, 8N1."""
    return size * BITS_PER_BYTE / baudrate


@dataclass(frozen=True, slots=True)
class Frame:
    """One frame as on the wire, without SYNC and CRCs; `flags` keeps the ignored bits b6..b7."""

    flags: int
    msg_id: int
    seq: int
    ref: int
    payload: bytes = b""

    @property
    def is_reply(self) -> bool:
        return bool(self.flags & FLAG_RESP)

    @property
    def is_event(self) -> bool:
        return bool(self.flags & FLAG_EVENT)

    @property
    def is_command(self) -> bool:
        return not self.flags & (FLAG_RESP | FLAG_EVENT)

    @property
    def kind(self) -> str:
        """'command', 'reply' or 'event'."""
        if self.is_reply:
            return "reply"
        return "event" if self.is_event else "command"


def encode_frame(frame: Frame) -> bytes:
    """The bytes of `frame` on the wire. Raises ValueError for a frame A.1 calls invalid."""
    if not 0 <= frame.flags <= 0xFF or not flags_valid(frame.flags):
        raise ValueError(f"invalid FLAGS {frame.flags:#04x}")
    if len(frame.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(frame.payload)} bytes exceeds {MAX_PAYLOAD}")
    try:
        header = _HEADER_FIELDS.pack(
            VERSION, frame.flags, frame.msg_id, frame.seq, frame.ref, len(frame.payload)
        )
    except struct.error as exc:
        raise ValueError(f"frame field out of range: {exc}") from None
    body = header + _HCRC.pack(crc16_ccitt_false(header)) + frame.payload
    return SYNC + body + _CRC.pack(crc32(body))


@dataclass(frozen=True)
class DecoderCounters:
    """What a receiver saw; bytes in = bytes of accepted frames + discarded + still buffered."""

    frames: int = 0
    discarded_bytes: int = 0
    header_crc_errors: int = 0
    payload_crc_errors: int = 0
    invalid_headers: int = 0
    timeouts: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


class FrameDecoder:
    """Streaming receiver: `feed(chunk, now)` returns the frames completed by that chunk.

    `now` is the monotonic time the chunk arrived (default: `time.monotonic()`); tests and the
    capture decoder pass it to make the stale-frame timeout deterministic. Not thread-safe:
    one decoder belongs to one reading thread.
    """

    def __init__(self, baudrate: int = 115200):
        if baudrate <= 0:
            raise ValueError(f"baudrate must be positive, not {baudrate!r}")
        self.baudrate = baudrate
        self._buffer = bytearray()
        # Stream offset of _buffer[0], and (stream offset, arrival time) of every chunk that
        # still has bytes buffered: a partial frame's age is that of the chunk holding its SYNC.
        self._base = 0
        self._arrivals: deque[tuple[int, float]] = deque()
        self._frames = 0
        self._discarded = 0
        self._header_crc_errors = 0
        self._payload_crc_errors = 0
        self._invalid_headers = 0
        self._timeouts = 0

    @property
    def counters(self) -> DecoderCounters:
        return DecoderCounters(
            frames=self._frames,
            discarded_bytes=self._discarded,
            header_crc_errors=self._header_crc_errors,
            payload_crc_errors=self._payload_crc_errors,
            invalid_headers=self._invalid_headers,
            timeouts=self._timeouts,
        )

    @property
    def buffered(self) -> int:
        """Bytes held back as the start of a frame that is not complete yet."""
        return len(self._buffer)

    @property
    def stale_at(self) -> float | None:
        """The time after which the partial frame at the head of the buffer is stale (on the
        clock `feed` is given), or None with nothing buffered. A receiver that must act on
        the timeout without waiting for more bytes, as a unit's firmware does, calls `poll()`
        then."""
        if not self._buffer:
            return None
        return self._arrivals[0][1] + self._patience_s()

    def poll(self, now: float | None = None) -> list[Frame]:
        """No bytes, only time: drop the partial frames that went stale by `now` (A.2) and
        return the complete frames that were held behind them, in order."""
        frames: list[Frame] = []
        self._expire(time.monotonic() if now is None else now, frames)
        return frames

    def feed(self, data: BytesLike, now: float | None = None) -> list[Frame]:
        """Take the next chunk of the stream; return the frames it completed, in order."""
        if now is None:
            now = time.monotonic()
        # A partial frame that went stale before this chunk arrived must not be completed by it.
        frames = self.poll(now)
        if data:
            self._arrivals.append((self._base + len(self._buffer), now))
            self._buffer += data
            self._scan(frames)
        return frames

    def flush(self) -> list[Frame]:
        """End of the stream: every partial frame left is stale; return the frames behind them."""
        frames: list[Frame] = []
        self._expire(math.inf, frames)
        return frames

    def _patience_s(self) -> float:
        """How long the partial frame at the head of the buffer may wait for its remaining bytes.

        Its own transfer time is that of the whole frame once its header has been checked (the
        scan only waits on a header that passed), else that of the shortest frame.
        """
        size = MIN_FRAME_SIZE
        if len(self._buffer) >= HEADER_SIZE:
            size += _HEADER.unpack_from(self._buffer, 2)[5]
        return STALE_AFTER_S + transfer_time_s(size, self.baudrate)

    def _expire(self, now: float, frames: list[Frame]) -> None:
        while self._buffer and now - self._arrivals[0][1] > self._patience_s():
            self._timeouts += 1
            self._discarded += 1
            self._consume(1)  # the first SYNC byte only, as for any failed check
            self._scan(frames)

    def _consume(self, count: int) -> None:
        del self._buffer[:count]
        self._base += count
        arrivals = self._arrivals
        if not self._buffer:
            arrivals.clear()
            return
        while len(arrivals) > 1 and arrivals[1][0] <= self._base:
            arrivals.popleft()

    def _scan(self, frames: list[Frame]) -> None:
        """Take every complete frame from the buffer; leave at most one partial one at its head."""
        buffer = self._buffer
        size = len(buffer)
        start = 0  # first byte not yet accepted or discarded
        discarded = 0
        with memoryview(buffer) as view:
            while True:
                sync = buffer.find(SYNC, start)
                if sync < 0:
                    # A trailing A5 may be the first half of a SYNC still on the wire.
                    keep = 1 if size > start and buffer[-1] == _SYNC_FIRST else 0
                    discarded += size - keep - start
                    start = size - keep
                    break
                discarded += sync - start
                start = sync
                available = size - sync
                # VER and FLAGS are judged as soon as they are here, so garbage is dropped
                # without waiting for a header's worth of bytes.
                if available >= 4 and (
                    buffer[sync + 2] != VERSION or not flags_valid(buffer[sync + 3])
                ):
                    self._invalid_headers += 1
                    discarded += 1
                    start += 1
                    continue
                if available < HEADER_SIZE:
                    break
                _, flags, msg_id, seq, ref, length, hcrc = _HEADER.unpack_from(buffer, sync + 2)
                if length > MAX_PAYLOAD:
                    self._invalid_headers += 1
                    discarded += 1
                    start += 1
                    continue
                # crc.py's functions, called directly: one Python call less per frame.
                if binascii.crc_hqx(view[sync + 2 : sync + 12], 0xFFFF) != hcrc:
                    self._header_crc_errors += 1
                    discarded += 1
                    start += 1
                    continue
                end = sync + HEADER_SIZE + length
                if size < end + CRC_SIZE:
                    break
                if zlib.crc32(view[sync + 2 : end]) != _CRC.unpack_from(buffer, end)[0]:
                    self._payload_crc_errors += 1
                    discarded += 1
                    start += 1
                    continue
                frames.append(Frame(flags, msg_id, seq, ref, bytes(view[sync + HEADER_SIZE : end])))
                self._frames += 1
                start = end + CRC_SIZE
        self._discarded += discarded
        self._consume(start)
