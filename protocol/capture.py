"""Capture files: every byte the host sent and received, with when (format in SPEC.md).

A capture is the evidence behind a failed run: `northbench decode` turns it back into frames,
replaying the arrival times so that the receiver's timeouts come out as they did live. The
reader also takes a plain raw dump of one direction (a logic analyser's or a terminal
program's), recognised by the absence of the capture magic.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Literal

from protocol.closing import Closing

Direction = Literal["tx", "rx"]  # from the host's point of view

# PNG-style magic: the high-bit byte catches 7-bit transfers, CR LF catches newline mangling.
MAGIC = b"\x89NBCAP\r\n"
FORMAT_VERSION = 1
_HEADER_LENGTH = struct.Struct("<I")
_RECORD = struct.Struct("<cdI")  # direction b"T"/b"R", monotonic seconds, byte count
_DIRECTION_CODES: dict[Direction, bytes] = {"tx": b"T", "rx": b"R"}
_DIRECTIONS: dict[bytes, Direction] = {code: name for name, code in _DIRECTION_CODES.items()}


class CaptureError(ValueError):
    """A file that starts like a capture but cannot be read as one."""


@dataclass(frozen=True)
class CaptureRecord:
    direction: Direction
    t: float | None  # host monotonic seconds; None for a raw dump, which has no times
    data: bytes


@dataclass(frozen=True)
class Capture:
    raw: bool  # True: a raw dump of one direction, one record, no times
    header: dict[str, Any]
    records: tuple[CaptureRecord, ...]
    truncated: bool = False  # the last record was cut short (the writer died mid-write)
    directions: tuple[Direction, ...] = ("tx", "rx")

    def elapsed_s(self, t: float | None) -> float | None:
        """Seconds from the start of the capture to monotonic time `t`."""
        return None if t is None else t - self.header["monotonic_s"]

    def wall_time(self, t: float | None) -> float | None:
        """The host's wall clock (Unix seconds) at monotonic time `t`."""
        elapsed = self.elapsed_s(t)
        return None if elapsed is None else self.header["wall_time_s"] + elapsed


class CaptureWriter(Closing):
    """Appends records to a capture file; safe to call from the link's two threads at once.

    Each record is flushed as written, so a capture cut short by a crash keeps everything up to
    its last complete record.
    """

    def __init__(self, path: Path | str, metadata: dict[str, Any] | None = None):
        self.path = Path(path)
        header = {
            "format": "northbench-capture",
            "version": FORMAT_VERSION,
            "wall_time_s": time.time(),
            "monotonic_s": time.monotonic(),
            **(metadata or {}),
        }
        encoded = json.dumps(header, sort_keys=True).encode("utf-8")
        self._lock = threading.Lock()
        self._file: BinaryIO = self.path.open("wb")
        self._file.write(MAGIC + _HEADER_LENGTH.pack(len(encoded)) + encoded)
        self._file.flush()

    def write(self, direction: Direction, t: float, data: bytes) -> None:
        """Record `data` as sent (tx) or received (rx) by the host at monotonic time `t`."""
        record = _RECORD.pack(_DIRECTION_CODES[direction], t, len(data)) + data
        with self._lock:
            if self._file.closed:
                return  # bytes still arriving while the link shuts down
            self._file.write(record)
            self._file.flush()

    def close(self) -> None:
        with self._lock:
            self._file.close()


def read_capture(path: Path | str, raw_direction: Direction = "rx") -> Capture:
    """Read a capture file, or a raw dump of `raw_direction` when the magic is absent.

    Raises OSError for an unreadable file and CaptureError for a damaged capture header or
    record; a capture cut short inside its last record reads with `truncated` set.
    """
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        return Capture(
            raw=True,
            header={},
            records=(CaptureRecord(raw_direction, None, data),),
            directions=(raw_direction,),
        )
    offset = len(MAGIC)
    if len(data) < offset + _HEADER_LENGTH.size:
        raise CaptureError("capture header cut short")
    (length,) = _HEADER_LENGTH.unpack_from(data, offset)
    offset += _HEADER_LENGTH.size
    if len(data) < offset + length:
        raise CaptureError("capture header cut short")
    header = _parse_header(data[offset : offset + length])
    offset += length
    records = []
    while offset < len(data):
        if len(data) < offset + _RECORD.size:
            break
        code, t, count = _RECORD.unpack_from(data, offset)
        direction = _DIRECTIONS.get(code)
        if direction is None:
            raise CaptureError(f"bad direction byte {code!r} in the record at byte {offset}")
        start = offset + _RECORD.size
        if len(data) < start + count:
            break
        records.append(CaptureRecord(direction, t, data[start : start + count]))
        offset = start + count
    # Complete records end exactly at the end of the file; a break leaves bytes behind.
    return Capture(False, header, tuple(records), truncated=offset < len(data))


def _parse_header(encoded: bytes) -> dict[str, Any]:
    try:
        header = json.loads(encoded.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CaptureError(f"capture header is not JSON: {exc}") from None
    if not isinstance(header, dict) or header.get("version") != FORMAT_VERSION:
        raise CaptureError(f"unsupported capture header {header!r:.80}")
    for key in ("wall_time_s", "monotonic_s"):
        if not isinstance(header.get(key), int | float):
            raise CaptureError(f"capture header lacks {key}")
    return header
