"""ICD part A transcribed for the tests, and an encoder built only from struct, zlib and
binascii: the independent truth the protocol package is checked against."""

from __future__ import annotations

import binascii
import dataclasses
import json
import math
import struct
import zlib
from pathlib import Path
from typing import Any

import protocol
from protocol import messages

GOLDEN_PATH = Path(protocol.__file__).parent / "golden" / "frames.json"

# A.3: id -> (ICD name, request class, request layout, reply class); the ICD's "-" is "<".
ICD_COMMANDS = {
    0x0001: ("GET_INFO", "GetInfo", "<", "Info"),
    0x0002: ("RESET", "Reset", "<", "Empty"),
    0x0003: ("SELF_TEST", "SelfTest", "<", "Accepted"),
    0x0004: ("SET_LATITUDE", "SetLatitude", "<d", "Latitude"),
    0x0005: ("GET_LATITUDE", "GetLatitude", "<", "LatitudeInfo"),
    0x0006: ("MEASURE", "Measure", "<I", "Accepted"),
    0x0007: ("GET_STATUS", "GetStatus", "<", "Status"),
    0x0008: ("GET_RESULT", "GetResult", "<", "Result"),
    0x0009: ("GET_RAW", "GetRaw", "<I", "Raw"),
    0x000A: ("SET_CAL", "SetCal", "<dd", "Cal"),
    0x000B: ("GET_CAL", "GetCal", "<", "Cal"),
    0x000C: ("ABORT", "Abort", "<", "Empty"),
    0x000D: ("POWER_OFF", "PowerOff", "<", "Empty"),
    0x000E: ("GET_SAMPLES", "GetSamples", "<IBHH", "Samples"),
}
ICD_EVENTS = {
    0x0081: ("HELLO", "Hello", "<I16s16sB"),
    0x0082: ("STATE", "StateChange", "<BBI"),
    0x0083: ("SELF_TEST_REPORT", "SelfTestReport", "<BH"),
    0x0084: ("RESULT", "ResultEvent", "<IddddIHf"),
    0x0085: ("SHUTDOWN", "Shutdown", "<B"),
}
ICD_NAK_ID = 0x007F

# Every fixed layout of A.3 by payload class; fields are in this order in the ICD.
FIXED_LAYOUTS = {
    **{request: layout for _, request, layout, _ in ICD_COMMANDS.values()},
    **{cls: layout for _, cls, layout in ICD_EVENTS.values()},
    "Info": "<16s16sBBHI",
    "Empty": "<",
    "Accepted": "<BI",
    "Latitude": "<d",
    "LatitudeInfo": "<dB",
    "Status": "<BBHIIIdfH",
    "Result": "<IddddIHf",
    "Cal": "<ddI",
}
RAW_POSITION = "<ddddIf"
SAMPLE = "<ffff"
SAMPLES_HEAD = "<IBHH"
NAK_HEAD = "<HHH"


def icd_frame(flags: int, msg_id: int, seq: int, ref: int, payload: bytes) -> bytes:
    """A.1 by hand: SYNC, header, CRC-16/CCITT-FALSE over 2..11, payload, CRC-32 over 2..end."""
    header = struct.pack("<BBHHHH", 1, flags, msg_id, seq, ref, len(payload))
    body = header + struct.pack("<H", binascii.crc_hqx(header, 0xFFFF)) + payload
    return b"\xa5\x5a" + body + struct.pack("<I", zlib.crc32(body))


def _packable(value: Any) -> Any:
    if value is None:
        return math.nan
    return value.encode("ascii") if isinstance(value, str) else value


def icd_payload(type_name: str, fields: dict[str, Any]) -> bytes:
    """A payload from the A.3 layouts, the fields taken in ICD order."""
    if type_name == "Raw":
        positions = b"".join(
            struct.pack(RAW_POSITION, *map(_packable, p.values())) for p in fields["positions"]
        )
        return struct.pack("<I", fields["result_id"]) + positions
    if type_name == "Samples":
        head = [fields[k] for k in ("result_id", "position", "offset", "count")]
        samples = b"".join(struct.pack(SAMPLE, *s.values()) for s in fields["samples"])
        return struct.pack(SAMPLES_HEAD, *head) + samples
    if type_name == "Nak":
        head = struct.pack(NAK_HEAD, fields["msg_id"], fields["code"], fields["detail"])
        return head + fields["text"].encode("utf-8")
    return struct.pack(FIXED_LAYOUTS[type_name], *map(_packable, fields.values()))


def golden_vectors() -> list[dict[str, Any]]:
    return json.loads(GOLDEN_PATH.read_text(encoding="utf-8"))["vectors"]


def build_message(type_name: str, fields: dict[str, Any]) -> messages.Packed:
    """The protocol package's dataclass for a golden vector's fields (null: NaN)."""
    values: dict[str, Any] = {}
    for name, value in fields.items():
        if name == "positions":
            value = tuple(messages.RawPosition(**p) for p in value)
        elif name == "samples":
            value = tuple(messages.Sample(**s) for s in value)
        elif value is None:
            value = math.nan
        values[name] = value
    return getattr(messages, type_name)(**values)


def same_values(a: Any, b: Any) -> bool:
    """Equality of decoded values, with NaN equal to NaN and dataclasses compared by field."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same_values(x, y) for x, y in zip(a, b, strict=True))
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(
            same_values(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    return bool(a == b)
