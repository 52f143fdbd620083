"""ICD A.2 on the emulated unit's side of the pty: a partial frame is dropped 50 ms plus its
own transfer time after its first byte arrived, on the unit's own timer, so the command held
behind it is answered although the host sends nothing more."""

from __future__ import annotations

import binascii
import struct
import time
import zlib

import pytest
import serial
from emulator_helpers import emulator, make_profile, ready_link

from protocol.frame import FrameDecoder

SCALE = 100.0  # READY after 0.6 wall seconds; idle power-off far beyond the test
# Two processes share a loaded 2-core machine: the unit's loop and the host's read may each
# run late by a scheduler tick or two. The emulated unit's own reply time is the loop's.
SCHEDULING_MARGIN_S = 0.1


def _header(msg_id: int, seq: int, length: int) -> bytes:
    """SYNC and the A.1 header with its HCRC, from struct and binascii alone."""
    fields = struct.pack("<BBHHHH", 1, 0x00, msg_id, seq, 0, length)
    return b"\xa5\x5a" + fields + struct.pack("<H", binascii.crc_hqx(fields, 0xFFFF))


def _command(msg_id: int, seq: int) -> bytes:
    """A complete command frame without payload: header, then CRC-32 over bytes 2..13."""
    header = _header(msg_id, seq, 0)
    return header + struct.pack("<I", zlib.crc32(header[2:]))


@pytest.mark.parametrize("baudrate", [115200, 9600])
def test_a_command_behind_a_stale_partial_frame_is_answered_with_the_host_silent(baudrate):
    truncated = _header(0x0001, 0x0102, 1000)  # passes HCRC, claims 1000 payload bytes
    get_status = _command(0x0007, 0x0103)
    assert b"\xa5\x5a" not in truncated[1:]  # the only SYNC left after the drop: GET_STATUS's
    # A.2: 50 ms plus the partial frame's own transfer time, 8N1 = 10 bits a byte, at the
    # line's baud rate. The line runs in wall time whatever the emulator's time scale.
    patience_s = 0.050 + (14 + 1000 + 4) * 10 / baudrate
    profile = make_profile(baudrate=baudrate)
    with emulator(profile, time_scale=SCALE) as emu:
        with ready_link(emu):
            pass  # READY; the link is closed again, so this port is the pty's only reader
        with serial.Serial(emu.unit_ports[0], baudrate=baudrate, timeout=3.0) as port:
            sent = time.monotonic()
            port.write(truncated + get_status)  # one burst, then silence
            written = time.monotonic()
            first = port.read(1)
            answered = time.monotonic()
            decoder = FrameDecoder(baudrate)
            frames = decoder.feed(first)
            deadline = answered + 0.5
            while not frames and time.monotonic() < deadline:
                frames += decoder.feed(port.read(port.in_waiting or 1))
    assert first, "no answer: the partial frame was never dropped"
    (reply,) = frames
    assert (reply.msg_id, reply.ref, reply.flags & 0x03) == (0x0007, 0x0103, 0x01)
    assert reply.payload[0] == 3  # STATUS state READY
    # Not before the partial frame is stale (the unit waits for the rest, as A.2 asks) ...
    assert answered - sent > patience_s
    # ... and at once after: no more bytes came from the host to release it.
    assert answered - written < patience_s + SCHEDULING_MARGIN_S
