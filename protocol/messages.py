"""The payloads of ICD A.3: one frozen dataclass per layout, with `encode()` and `decode()`.

Decoding is tolerant, because a unit under test is exactly the thing that may send nonsense
and the bench must still be able to report what it sent: extra payload bytes are ignored
(A.2: later versions only append fields), an enum value the ICD does not know stays a plain
int, strings decode with replacement characters. Only a payload shorter than its layout is
refused (`PayloadTooShort`; a unit answers it with NAK BAD_LENGTH). Encoding is strict: what
the bench or the emulator sends must be exactly what the ICD allows.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any, ClassVar, Self

from protocol.crc import crc32
from protocol.frame import Frame

SERIAL_SIZE = 16  # serial and firmware strings, ASCII, NUL-padded
NAK_TEXT_MAX = 64  # bytes of UTF-8 after the NAK's three fields
SAMPLES_MAX = 60  # GET_SAMPLES count limit


class MsgId(IntEnum):
    GET_INFO = 0x0001
    RESET = 0x0002
    SELF_TEST = 0x0003
    SET_LATITUDE = 0x0004
    GET_LATITUDE = 0x0005
    MEASURE = 0x0006
    GET_STATUS = 0x0007
    GET_RESULT = 0x0008
    GET_RAW = 0x0009
    SET_CAL = 0x000A
    GET_CAL = 0x000B
    ABORT = 0x000C
    POWER_OFF = 0x000D
    GET_SAMPLES = 0x000E
    NAK = 0x007F
    HELLO = 0x0081
    STATE = 0x0082
    SELF_TEST_REPORT = 0x0083
    RESULT = 0x0084
    SHUTDOWN = 0x0085


class NakCode(IntEnum):
    UNKNOWN_MSG = 0x0001
    BAD_LENGTH = 0x0002
    PARAM_RANGE = 0x0003
    BUSY = 0x0101
    NOT_READY = 0x0102
    NO_RESULT = 0x0103
    SELF_TEST_FAILED = 0x0201
    CAL_WRITE_FAILED = 0x0301


class State(IntEnum):
    BOOT = 1
    SPIN_UP = 2
    READY = 3
    SELF_TEST = 4
    SAMPLING_A = 5
    INDEXING = 6
    SAMPLING_B = 7
    COMPUTING = 8
    FAULT = 9


class LatitudeSource(IntEnum):
    PANEL_DIAL = 0
    REMOTE = 1


class ShutdownReason(IntEnum):
    AUTOMATIC = 1
    COMMANDED = 2
    FAULT = 3


class Capabilities(IntFlag):
    AUTO_MEASURE = 0x01
    GET_SAMPLES = 0x02


class StatusFlags(IntFlag):
    LATITUDE_REMOTE = 0x01
    RESULT_AVAILABLE = 0x02
    SELF_TEST_PASSED = 0x04
    FAULT = 0x08


class ResultFlags(IntFlag):
    VALID = 0x01
    TILT_EXCEEDED = 0x02
    MOTION = 0x04
    ABORTED = 0x08
    CAL_APPLIED = 0x10
    AUTO = 0x20


class SelfTestFaults(IntFlag):
    POWER = 0x01
    SPIN = 0x02
    REBALANCE = 0x04
    GYRO = 0x08
    ACCEL = 0x10
    INDEXER = 0x20
    TEMPERATURE = 0x40
    MEMORY = 0x80


class MessageError(ValueError):
    """A payload that cannot be read as the message its frame names."""


class PayloadTooShort(MessageError):
    def __init__(self, name: str, needed: int, got: int):
        super().__init__(f"{name} needs {needed} payload bytes, got {got}")
        self.needed = needed
        self.got = got


class UnknownMessage(MessageError):
    pass


def _enum_or_int(enum: type[IntEnum]) -> Callable[[int], IntEnum | int]:
    """A decoder keeping values the ICD does not name as ints: they are data to report."""

    def convert(value: int) -> IntEnum | int:
        try:
            return enum(value)
        except ValueError:
            return value

    return convert


def _ascii_field(text: str) -> bytes:
    raw = text.encode("ascii")
    if len(raw) > SERIAL_SIZE:
        raise ValueError(f"{text!r} is longer than {SERIAL_SIZE} bytes")
    return raw  # struct's "16s" adds the NUL padding


def _ascii_text(raw: bytes) -> str:
    """Only the trailing NULs are padding; anything else the unit sent is kept, as data."""
    return raw.rstrip(b"\0").decode("ascii", errors="replace")


# The serial and firmware fields of INFO and HELLO.
_TEXT_DECODE: Mapping[str, Callable[[Any], Any]] = {
    "serial": _ascii_text,
    "firmware": _ascii_text,
}
_TEXT_ENCODE: Mapping[str, Callable[[Any], Any]] = {
    "serial": _ascii_field,
    "firmware": _ascii_field,
}


class Packed:
    """Base of every payload: a fixed little-endian layout, one struct item per field in order.

    `_DECODE` / `_ENCODE` map a field name to the conversion between the struct value and the
    field (enums, flags, strings); other fields pass through unchanged.
    """

    __slots__ = ()
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {}
    _ENCODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {}

    def encode(self) -> bytes:
        values = []
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            convert = self._ENCODE.get(field.name)
            values.append(convert(value) if convert else value)
        try:
            return self._LAYOUT.pack(*values)
        except struct.error as exc:
            raise ValueError(f"{type(self).__name__}: {exc}") from None

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        _require(cls, payload, cls._LAYOUT.size)
        values = cls._LAYOUT.unpack_from(payload)
        kwargs = {}
        for field, value in zip(dataclasses.fields(cls), values, strict=True):
            convert = cls._DECODE.get(field.name)
            kwargs[field.name] = convert(value) if convert else value
        return cls(**kwargs)


def _require(cls: type, payload: bytes, needed: int) -> None:
    if len(payload) < needed:
        raise PayloadTooShort(cls.__name__, needed, len(payload))


# Commands. Empty ones still get a class each, so the type says what was asked.


@dataclass(frozen=True, slots=True)
class GetInfo(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_INFO


@dataclass(frozen=True, slots=True)
class Reset(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.RESET


@dataclass(frozen=True, slots=True)
class SelfTest(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.SELF_TEST


@dataclass(frozen=True, slots=True)
class SetLatitude(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.SET_LATITUDE
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<d")
    latitude_deg: float


@dataclass(frozen=True, slots=True)
class GetLatitude(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_LATITUDE


@dataclass(frozen=True, slots=True)
class Measure(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.MEASURE
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<I")
    sample_ms: int = 0  # 0: the unit's default sample time


@dataclass(frozen=True, slots=True)
class GetStatus(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_STATUS


@dataclass(frozen=True, slots=True)
class GetResult(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_RESULT


@dataclass(frozen=True, slots=True)
class GetRaw(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_RAW
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<I")
    result_id: int = 0  # 0: the latest result


@dataclass(frozen=True, slots=True)
class SetCal(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.SET_CAL
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<dd")
    eta_deg: float
    mu_deg: float


def calibration_crc(eta_deg: float, mu_deg: float) -> int:
    """ICD A.3: CAL's crc32, over the 16 stored bytes `<dd` (SET_CAL's payload)."""
    return crc32(SetCal(eta_deg, mu_deg).encode())


@dataclass(frozen=True, slots=True)
class GetCal(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_CAL


@dataclass(frozen=True, slots=True)
class Abort(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.ABORT


@dataclass(frozen=True, slots=True)
class PowerOff(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.POWER_OFF


@dataclass(frozen=True, slots=True)
class GetSamples(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.GET_SAMPLES
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<IBHH")
    result_id: int
    position: int
    offset: int
    count: int


# Replies. Their MSG_ID is the command's, so they carry none of their own (NAK aside).


@dataclass(frozen=True, slots=True)
class Info(Packed):
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<16s16sBBHI")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {
        **_TEXT_DECODE,
        "capabilities": Capabilities,
    }
    _ENCODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = _TEXT_ENCODE
    serial: str
    firmware: str
    protocol_version: int
    reserved: int
    capabilities: Capabilities
    boot_id: int


@dataclass(frozen=True, slots=True)
class Empty(Packed):
    """The reply of RESET, ABORT and POWER_OFF."""


@dataclass(frozen=True, slots=True)
class Accepted(Packed):
    """The reply of SELF_TEST and MEASURE: the operation started and should last this long."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BI")
    accepted: int
    expected_ms: int


@dataclass(frozen=True, slots=True)
class Latitude(Packed):
    """SET_LATITUDE's reply: the latitude now in effect."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<d")
    latitude_deg: float


@dataclass(frozen=True, slots=True)
class LatitudeInfo(Packed):
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<dB")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {"source": _enum_or_int(LatitudeSource)}
    latitude_deg: float
    source: LatitudeSource | int


@dataclass(frozen=True, slots=True)
class Status(Packed):
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBHIIIdfH")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {
        "state": _enum_or_int(State),
        "flags": StatusFlags,
    }
    state: State | int
    progress_pct: int
    flags: StatusFlags
    boot_id: int
    uptime_ms: int
    idle_ms: int
    latitude_deg: float
    temperature_c: float
    last_error: int


@dataclass(frozen=True, slots=True)
class _ResultPayload(Packed):
    """The RESULT layout, shared by GET_RESULT's reply and the RESULT event."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<IddddIHf")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {"flags": ResultFlags}
    result_id: int
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float
    latitude_deg: float
    duration_ms: int
    flags: ResultFlags
    sigma_deg: float


@dataclass(frozen=True, slots=True)
class Result(_ResultPayload):
    """GET_RESULT's reply."""


@dataclass(frozen=True, slots=True)
class RawPosition(Packed):
    """The means over one index position (A.4), uncompensated."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<ddddIf")
    gx_dph: float
    gy_dph: float
    ax_g: float
    ay_g: float
    samples: int
    temperature_c: float


@dataclass(frozen=True, slots=True)
class Raw(Packed):
    """GET_RAW's reply: position 0, then position 1."""

    _HEAD: ClassVar[struct.Struct] = struct.Struct("<I")
    result_id: int
    positions: tuple[RawPosition, RawPosition]

    def encode(self) -> bytes:
        if len(self.positions) != 2:
            raise ValueError(f"Raw needs 2 positions, not {len(self.positions)}")
        return self._HEAD.pack(self.result_id) + b"".join(p.encode() for p in self.positions)

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        size = RawPosition._LAYOUT.size
        _require(cls, payload, cls._HEAD.size + 2 * size)
        (result_id,) = cls._HEAD.unpack_from(payload)
        first, second = (RawPosition.decode(payload[cls._HEAD.size + k * size :]) for k in range(2))
        return cls(result_id, (first, second))


@dataclass(frozen=True, slots=True)
class Cal(Packed):
    """SET_CAL's and GET_CAL's reply; crc32 is over the 16 stored bytes `<dd`."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<ddI")
    eta_deg: float
    mu_deg: float
    crc32: int


@dataclass(frozen=True, slots=True)
class Sample(Packed):
    """One 1 Hz sample behind RAW's means."""

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<ffff")
    gx_dph: float
    gy_dph: float
    ax_g: float
    ay_g: float


# The four sensor channels of a sample and of a position's means, in wire order.
SENSOR_CHANNELS: tuple[str, ...] = tuple(field.name for field in dataclasses.fields(Sample))


@dataclass(frozen=True, slots=True)
class Samples(Packed):
    """GET_SAMPLES's reply: the request's four fields (count as returned), then the samples."""

    _HEAD: ClassVar[struct.Struct] = struct.Struct("<IBHH")
    result_id: int
    position: int
    offset: int
    count: int
    samples: tuple[Sample, ...]

    def encode(self) -> bytes:
        if self.count != len(self.samples):
            raise ValueError(f"Samples count {self.count} != {len(self.samples)} samples")
        try:
            head = self._HEAD.pack(self.result_id, self.position, self.offset, self.count)
        except struct.error as exc:
            raise ValueError(f"Samples: {exc}") from None
        return head + b"".join(s.encode() for s in self.samples)

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        _require(cls, payload, cls._HEAD.size)
        result_id, position, offset, count = cls._HEAD.unpack_from(payload)
        size = Sample._LAYOUT.size
        _require(cls, payload, cls._HEAD.size + count * size)
        body = payload[cls._HEAD.size : cls._HEAD.size + count * size]
        samples = tuple(Sample(*values) for values in Sample._LAYOUT.iter_unpack(body))
        return cls(result_id, position, offset, count, samples)


@dataclass(frozen=True, slots=True)
class Nak(Packed):
    """A refusal: the NAK'd msg_id, a code, a numeric detail, then 0..64 bytes of UTF-8 text."""

    MSG_ID: ClassVar[MsgId] = MsgId.NAK
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HHH")
    msg_id: MsgId | int
    code: NakCode | int
    detail: int = 0
    text: str = ""

    def encode(self) -> bytes:
        text = self.text.encode("utf-8")
        if len(text) > NAK_TEXT_MAX:
            raise ValueError(f"NAK text is {len(text)} bytes, at most {NAK_TEXT_MAX}")
        try:
            return self._HEAD.pack(self.msg_id, self.code, self.detail) + text
        except struct.error as exc:
            raise ValueError(f"Nak: {exc}") from None

    @classmethod
    def decode(cls, payload: bytes) -> Self:
        _require(cls, payload, cls._HEAD.size)
        msg_id, code, detail = cls._HEAD.unpack_from(payload)
        text = payload[cls._HEAD.size : cls._HEAD.size + NAK_TEXT_MAX]
        return cls(
            _enum_or_int(MsgId)(msg_id),
            _enum_or_int(NakCode)(code),
            detail,
            text.decode("utf-8", errors="replace"),
        )


# Events.


@dataclass(frozen=True, slots=True)
class Hello(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.HELLO
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<I16s16sB")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = _TEXT_DECODE
    _ENCODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = _TEXT_ENCODE
    boot_id: int
    serial: str
    firmware: str
    protocol_version: int


@dataclass(frozen=True, slots=True)
class StateChange(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.STATE
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBI")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {"state": _enum_or_int(State)}
    state: State | int
    progress_pct: int
    uptime_ms: int


@dataclass(frozen=True, slots=True)
class SelfTestReport(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.SELF_TEST_REPORT
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BH")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {"faults": SelfTestFaults}
    passed: int
    faults: SelfTestFaults


@dataclass(frozen=True, slots=True)
class ResultEvent(_ResultPayload):
    MSG_ID: ClassVar[MsgId] = MsgId.RESULT


@dataclass(frozen=True, slots=True)
class Shutdown(Packed):
    MSG_ID: ClassVar[MsgId] = MsgId.SHUTDOWN
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<B")
    _DECODE: ClassVar[Mapping[str, Callable[[Any], Any]]] = {"reason": _enum_or_int(ShutdownReason)}
    reason: ShutdownReason | int


COMMANDS: dict[MsgId, tuple[type[Packed], type[Packed]]] = {
    MsgId.GET_INFO: (GetInfo, Info),
    MsgId.RESET: (Reset, Empty),
    MsgId.SELF_TEST: (SelfTest, Accepted),
    MsgId.SET_LATITUDE: (SetLatitude, Latitude),
    MsgId.GET_LATITUDE: (GetLatitude, LatitudeInfo),
    MsgId.MEASURE: (Measure, Accepted),
    MsgId.GET_STATUS: (GetStatus, Status),
    MsgId.GET_RESULT: (GetResult, Result),
    MsgId.GET_RAW: (GetRaw, Raw),
    MsgId.SET_CAL: (SetCal, Cal),
    MsgId.GET_CAL: (GetCal, Cal),
    MsgId.ABORT: (Abort, Empty),
    MsgId.POWER_OFF: (PowerOff, Empty),
    MsgId.GET_SAMPLES: (GetSamples, Samples),
}

EVENTS: dict[MsgId, type[Packed]] = {
    MsgId.HELLO: Hello,
    MsgId.STATE: StateChange,
    MsgId.SELF_TEST_REPORT: SelfTestReport,
    MsgId.RESULT: ResultEvent,
    MsgId.SHUTDOWN: Shutdown,
}


def msg_name(msg_id: int) -> str:
    """The ICD's name of a message id, or its hex value for an id the ICD does not have."""
    try:
        return MsgId(msg_id).name
    except ValueError:
        return f"0x{msg_id:04X}"


def message_type(frame: Frame) -> type[Packed]:
    """The payload class a frame carries, by its kind and MSG_ID; UnknownMessage if none."""
    if frame.is_event:
        found = EVENTS.get(frame.msg_id)
    elif frame.is_reply:
        pair = COMMANDS.get(frame.msg_id)
        found = Nak if frame.msg_id == MsgId.NAK else pair[1] if pair else None
    else:
        pair = COMMANDS.get(frame.msg_id)
        found = pair[0] if pair else None
    if found is None:
        raise UnknownMessage(f"no {frame.kind} {msg_name(frame.msg_id)} in ICD A.3")
    return found


def decode_message(frame: Frame) -> Packed:
    """The payload of a frame as its dataclass; raises PayloadTooShort or UnknownMessage."""
    return message_type(frame).decode(frame.payload)


def enum_name(value: IntEnum | int) -> str:
    """A state's or code's name, or the number itself when it is one the ICD does not name."""
    return value.name if isinstance(value, IntEnum) else str(value)


def message_fields(message: Packed) -> dict[str, Any]:
    """The fields as JSON-ready values: enum names, flag-name lists, null for NaN/inf."""
    return {
        field.name: _json_value(getattr(message, field.name))
        for field in dataclasses.fields(message)
    }


def _json_value(value: Any) -> Any:
    if isinstance(value, IntFlag):
        return _flag_names(value)
    if isinstance(value, IntEnum):
        return value.name
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Packed):
        return message_fields(value)
    if isinstance(value, tuple):
        return [_json_value(item) for item in value]
    return value


def _flag_names(flags: IntFlag) -> list[str]:
    """Names of the set bits; a bit the ICD does not define shows as 'bitN', not lost."""
    members = list(type(flags))
    names = [str(member.name) for member in members if member & flags]
    unknown = int(flags) & ~sum(member.value for member in members)
    names.extend(f"bit{bit}" for bit in range(unknown.bit_length()) if unknown >> bit & 1)
    return names
