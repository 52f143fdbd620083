"""Capture files as SPEC.md describes them, written and read back, damaged and raw."""

import json
import struct

import pytest

from protocol.capture import MAGIC, CaptureError, CaptureWriter, read_capture


def test_records_read_back_in_order_with_their_times(tmp_path):
    path = tmp_path / "link.nbcap"
    with CaptureWriter(path, {"url": "/dev/ttyUSB0", "baudrate": 38400}) as writer:
        writer.write("tx", 100.25, b"\xa5\x5a\x01")
        writer.write("rx", 100.5, b"")
        writer.write("rx", 101.0, bytes(range(256)))
    capture = read_capture(path)
    assert not capture.raw and not capture.truncated
    assert [(r.direction, r.t, r.data) for r in capture.records] == [
        ("tx", 100.25, b"\xa5\x5a\x01"),
        ("rx", 100.5, b""),
        ("rx", 101.0, bytes(range(256))),
    ]
    header = capture.header
    assert (header["url"], header["baudrate"]) == ("/dev/ttyUSB0", 38400)
    assert capture.wall_time(101.0) == pytest.approx(
        header["wall_time_s"] + 101.0 - header["monotonic_s"]
    )


def test_the_file_layout_is_the_documented_one(tmp_path):
    path = tmp_path / "c.nbcap"
    with CaptureWriter(path) as writer:
        writer.write("rx", 2.5, b"AB")
    data = path.read_bytes()
    assert data[:8] == b"\x89NBCAP\r\n"
    (length,) = struct.unpack_from("<I", data, 8)
    header = json.loads(data[12 : 12 + length])
    assert (header["format"], header["version"]) == ("northbench-capture", 1)
    assert data[12 + length :] == b"R" + struct.pack("<dI", 2.5, 2) + b"AB"


def test_a_capture_cut_inside_its_last_record_keeps_the_others(tmp_path):
    path = tmp_path / "cut.nbcap"
    with CaptureWriter(path) as writer:
        writer.write("tx", 1.0, b"first")
        writer.write("rx", 2.0, b"second record")
    path.write_bytes(path.read_bytes()[:-4])
    capture = read_capture(path)
    assert capture.truncated
    assert [r.data for r in capture.records] == [b"first"]


def test_a_file_without_the_magic_is_a_raw_dump_of_one_direction(tmp_path):
    path = tmp_path / "dump.bin"
    path.write_bytes(b"\xa5\x5a\x01\x00 anything")
    capture = read_capture(path, raw_direction="tx")
    assert capture.raw
    assert [(r.direction, r.t, r.data) for r in capture.records] == [
        ("tx", None, b"\xa5\x5a\x01\x00 anything")
    ]


@pytest.mark.parametrize(
    "content",
    [
        MAGIC + b"\x05",  # header length cut short
        MAGIC + struct.pack("<I", 50) + b"{}",  # header cut short
        MAGIC + struct.pack("<I", 3) + b"{x}",  # not JSON
        MAGIC + struct.pack("<I", 14) + b'{"version": 9}',  # unknown version
    ],
)
def test_a_damaged_header_is_an_error(tmp_path, content):
    path = tmp_path / "bad.nbcap"
    path.write_bytes(content)
    with pytest.raises(CaptureError):
        read_capture(path)


def test_a_bad_direction_byte_is_an_error(tmp_path):
    path = tmp_path / "bad.nbcap"
    with CaptureWriter(path) as writer:
        writer.write("tx", 1.0, b"x")
    data = bytearray(path.read_bytes())
    data[-(1 + 12 + 1)] = ord("Q")
    path.write_bytes(bytes(data))
    with pytest.raises(CaptureError, match="direction"):
        read_capture(path)
