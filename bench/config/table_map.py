"""A rate table's Modbus register map, loaded from a TOML file (ICD part B is the default).

The bench's driver and the emulated table's server both work only through this map, so a
table with other addresses, scaling, word order or without tilt axes is a new map file, not
new code (ICD part B). The map also holds the table's vocabulary: the axis names, the
commands, modes, status bits and fault codes, each named here and numbered by the file.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Sequence
from enum import StrEnum
from functools import cached_property
from pathlib import Path
from typing import Annotated, ClassVar, Literal, NamedTuple

from pydantic import Field, field_validator, model_validator

from bench.attitude import GimbalChain
from bench.config.loader import StrictModel, load_toml
from bench.errors import BadInput

# Outer to inner: the table's angles are the case's 3-2-1 Euler angles (ICD part B).
AXES = ("azimuth", "pitch", "roll")
GimbalPosition = Literal["outer", "middle", "inner"]
GIMBAL_POSITIONS: tuple[GimbalPosition, ...] = ("outer", "middle", "inner")
# ICD part B's chain: each axis's place when its map section does not give one.
ICD_GIMBAL_POSITION: dict[str, GimbalPosition] = dict(zip(AXES, GIMBAL_POSITIONS, strict=True))

WordOrder = Literal["big", "little"]
RegisterType = Literal["f32", "u16", "i16", "u32", "i32"]
_STRUCT_CODE = {"f32": "f", "u16": "H", "i16": "h", "u32": "I", "i32": "i"}
_UNSIGNED = ("u16", "u32")


class TableAttitude(NamedTuple):
    """The table's angles in degrees; an axis the table lacks reads 0 (it is level)."""

    azimuth_deg: float
    pitch_deg: float
    roll_deg: float


class Command(StrEnum):
    GO = "go"
    STOP = "stop"
    HOME = "home"
    CLEAR_FAULT = "clear_fault"


class Mode(StrEnum):
    STOP = "stop"
    POSITION = "position"
    RATE = "rate"


class Fault(StrEnum):
    NONE = "none"
    FOLLOWING_ERROR = "following_error"
    TRAVEL_LIMIT = "travel_limit"
    EMERGENCY_STOP = "emergency_stop"


class StatusBit(StrEnum):
    IN_POSITION = "in_position"
    MOVING = "moving"
    FAULT = "fault"
    HOMED = "homed"
    ESTOP = "estop"


class Register(StrictModel):
    """One value in the map: engineering value = raw * scale.

    32-bit values take two registers; `word_order` "big" puts the high word first. Bytes
    within a register are always high byte first (Modbus).
    """

    address: int = Field(ge=0, le=65535)
    type: RegisterType
    word_order: WordOrder  # filled from the map's top-level `word_order` when absent
    scale: float = 1.0

    @field_validator("scale")
    @classmethod
    def _usable_scale(cls, scale: float) -> float:
        if not (math.isfinite(scale) and scale != 0.0):
            raise ValueError("must be finite and non-zero")
        return scale

    @property
    def words(self) -> int:
        return 1 if self.type in ("u16", "i16") else 2

    @property
    def addresses(self) -> range:
        return range(self.address, self.address + self.words)

    @property
    def is_integer(self) -> bool:
        return self.type != "f32"

    def encode(self, value: float) -> list[int]:
        """Register words for an engineering value; ValueError if it does not fit."""
        raw = value / self.scale
        code = _STRUCT_CODE[self.type]
        try:
            packed = struct.pack(">" + code, round(raw) if self.is_integer else raw)
        except (struct.error, OverflowError, ValueError) as exc:
            raise ValueError(f"{value!r} does not fit a {self.type} register: {exc}") from None
        words = [int.from_bytes(packed[i : i + 2], "big") for i in range(0, len(packed), 2)]
        return words if self.word_order == "big" else words[::-1]

    def decode(self, words: Sequence[int]) -> float:
        """The engineering value of this register's words (an int for unscaled integers)."""
        ordered = list(words) if self.word_order == "big" else list(words)[::-1]
        raw = struct.unpack(
            ">" + _STRUCT_CODE[self.type], b"".join(w.to_bytes(2, "big") for w in ordered)
        )[0]
        return raw if self.scale == 1.0 and self.is_integer else raw * self.scale


class _RegisterBlock(StrictModel):
    """A table of named registers (TableMap checks that no two share an address)."""

    @cached_property
    def fields(self) -> dict[str, Register]:
        """The registers this map defines, by name, in address order."""
        present = {name: getattr(self, name) for name in type(self).model_fields}
        defined = {name: reg for name, reg in present.items() if reg is not None}
        return dict(sorted(defined.items(), key=lambda item: item[1].address))


class HoldingRegisters(_RegisterBlock):
    """Function codes 3, 6, 16: what the bench writes."""

    target_azimuth_deg: Register
    target_pitch_deg: Register | None = None
    target_roll_deg: Register | None = None
    rate_dps: Register
    slew_dps: Register
    mode: Register
    command: Register


class InputRegisters(_RegisterBlock):
    """Function code 4: what the table reports."""

    azimuth_deg: Register
    pitch_deg: Register | None = None
    roll_deg: Register | None = None
    azimuth_rate_dps: Register
    status: Register
    fault_code: Register
    move_count: Register


class Travel(StrictModel):
    """An axis's allowed targets in degrees (azimuth: the range a target may be given in)."""

    min_deg: float
    max_deg: float

    @model_validator(mode="after")
    def _ordered(self):
        if not self.min_deg < self.max_deg:
            raise ValueError("min_deg must be below max_deg")
        return self

    def allows(self, value_deg: float) -> bool:
        return self.min_deg <= value_deg <= self.max_deg


class Axis(Travel):
    """One axis: its travel, its place in the gimbal chain and its sense.

    `gimbal` None takes ICD part B's place (azimuth outer, pitch middle, roll inner). `sense`
    -1: a positive angle turns the platform left-handed about the axis (azimuth about down,
    pitch about the platform's y, roll about its x), i.e. the other way than the ICD's.
    """

    gimbal: GimbalPosition | None = None
    sense: Literal[1, -1] = 1


class Axes(StrictModel):
    """Which axes the table has: azimuth always, pitch and roll when their travel is given."""

    azimuth: Axis
    pitch: Axis | None = None
    roll: Axis | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(axis for axis in AXES if getattr(self, axis) is not None)

    def travel(self, axis: str) -> Axis:
        return getattr(self, axis)

    def gimbal_position(self, axis: str) -> GimbalPosition:
        """Where a present axis sits in the chain: its map's `gimbal`, else ICD part B's."""
        return self.travel(axis).gimbal or ICD_GIMBAL_POSITION[axis]

    @property
    def gimbal_chain(self) -> GimbalChain:
        """(axis, sense) from the outer gimbal to the inner one, for `case_attitude`. An axis
        the table lacks always reads 0, an identity turn: it goes last, with sense +1."""
        present = sorted(self.names, key=lambda a: GIMBAL_POSITIONS.index(self.gimbal_position(a)))
        absent = [axis for axis in AXES if axis not in self.names]
        return tuple((a, self.travel(a).sense) for a in present) + tuple((a, 1) for a in absent)


CoilAddress = Annotated[int, Field(ge=0, le=65535)]


class Coils(StrictModel):
    """`dut_power`: one coil powering every unit, or a list with one coil per slot."""

    dut_power: CoilAddress | list[CoilAddress]

    @field_validator("dut_power")
    @classmethod
    def _distinct(cls, value: int | list[int]) -> int | list[int]:
        if isinstance(value, list) and (not value or len(set(value)) != len(value)):
            raise ValueError("a per-slot list must be non-empty with distinct coils")
        return value

    @property
    def addresses(self) -> tuple[int, ...]:
        """Coil addresses; index i is power coil i (slot i when there is one per slot)."""
        return tuple(self.dut_power) if isinstance(self.dut_power, list) else (self.dut_power,)

    @property
    def per_slot(self) -> bool:
        return isinstance(self.dut_power, list)


class _CodeTable(StrictModel):
    """Names to numbers (the field names are the values of `names`); numbers distinct."""

    names: ClassVar[type[StrEnum]]

    @model_validator(mode="after")
    def _distinct(self):
        codes = list(self.model_dump().values())
        if len(set(codes)) != len(codes):
            raise ValueError(f"two names share one number: {codes}")
        return self

    def code(self, name: StrEnum) -> int:
        return getattr(self, name.value)

    def lookup(self, code: int) -> StrEnum | None:
        """The name numbered `code`, None for a number the map does not define."""
        return next((name for name in self.names if self.code(name) == code), None)

    def items(self) -> Iterator[tuple[StrEnum, int]]:
        return ((name, self.code(name)) for name in self.names)


Code = Annotated[int, Field(ge=0, le=0xFFFF_FFFF)]
Bit = Annotated[int, Field(ge=0, le=31)]


class Commands(_CodeTable):
    """Codes written to `command`; 0 is what the register reads once a command is taken."""

    names: ClassVar = Command
    go: Annotated[int, Field(ge=1, le=0xFFFF_FFFF)]
    stop: Annotated[int, Field(ge=1, le=0xFFFF_FFFF)]
    home: Annotated[int, Field(ge=1, le=0xFFFF_FFFF)]
    clear_fault: Annotated[int, Field(ge=1, le=0xFFFF_FFFF)]


class Modes(_CodeTable):
    names: ClassVar = Mode
    stop: Code
    position: Code
    rate: Code


class FaultCodes(_CodeTable):
    names: ClassVar = Fault
    none: Code
    following_error: Code
    travel_limit: Code
    emergency_stop: Code


class StatusBits(_CodeTable):
    """Bit numbers (0 = least significant) of the `status` register."""

    names: ClassVar = StatusBit
    in_position: Bit
    moving: Bit
    fault: Bit
    homed: Bit
    estop: Bit

    def encode(self, bits: frozenset[StatusBit]) -> int:
        return sum(1 << self.code(bit) for bit in bits)

    def decode(self, word: int) -> frozenset[StatusBit]:
        return frozenset(bit for bit, number in self.items() if word >> number & 1)


class TableMap(StrictModel):
    """A whole map file. Build it with `load_table_map`, which also checks consistency."""

    device_id: int = Field(ge=1, le=247)
    word_order: WordOrder = "big"
    slew_default_dps: float = Field(gt=0.0, allow_inf_nan=False)
    rate_limit_dps: float = Field(gt=0.0, allow_inf_nan=False)
    axes: Axes
    holding: HoldingRegisters
    input: InputRegisters
    # None: the units are powered from outside the table (a bench supply the bench cannot switch).
    coils: Coils | None = None
    status_bits: StatusBits
    modes: Modes
    commands: Commands
    fault_codes: FaultCodes

    @model_validator(mode="before")
    @classmethod
    def _default_word_order(cls, data: object) -> object:
        """A register without its own word_order takes the map's top-level one."""
        if not isinstance(data, dict):
            return data
        order = data.get("word_order", "big")
        filled = dict(data)
        for section in ("holding", "input"):
            registers = data.get(section)
            if isinstance(registers, dict):
                filled[section] = {
                    name: {"word_order": order, **reg} if isinstance(reg, dict) else reg
                    for name, reg in registers.items()
                }
        return filled

    def has_axis(self, axis: str) -> bool:
        return axis in self.axes.names

    def inconsistencies(self) -> Iterator[tuple[str, object, str]]:
        """(key, value, problem) for each rule across sections that the map breaks."""
        holder: dict[str, str] = {}
        for axis in self.axes.names:
            position = self.axes.gimbal_position(axis)
            if position in holder:
                implied = "" if self.axes.travel(axis).gimbal else " (ICD part B's, not given)"
                problem = f"also the place of axes.{holder[position]}{implied}"
                yield f"axes.{axis}.gimbal", position, problem
            holder.setdefault(position, axis)
        for section in ("holding", "input"):
            owner: dict[int, str] = {}
            for name, reg in getattr(self, section).fields.items():
                for address in reg.addresses:
                    if address in owner:
                        problem = f"overlaps {owner[address]}"
                        yield f"{section}.{name}.address", reg.address, problem
                    owner.setdefault(address, name)
        for axis in AXES:
            for section, name in (("holding", f"target_{axis}_deg"), ("input", f"{axis}_deg")):
                register = getattr(self, section).fields.get(name)
                if self.has_axis(axis) and register is None:
                    yield f"{section}.{name}", None, f"missing for axis {axis}"
                if not self.has_axis(axis) and register is not None:
                    yield f"{section}.{name}", register.address, f"[axes.{axis}] is not given"
        counters = {
            "holding.mode": self.holding.mode,
            "holding.command": self.holding.command,
            "input.status": self.input.status,
            "input.fault_code": self.input.fault_code,
            "input.move_count": self.input.move_count,
        }
        for key, register in counters.items():
            if register.type not in _UNSIGNED or register.scale != 1.0:
                yield f"{key}.type", register.type, "must be u16 or u32 with scale 1"
        for key, table, register in (
            ("modes", self.modes, self.holding.mode),
            ("commands", self.commands, self.holding.command),
            ("fault_codes", self.fault_codes, self.input.fault_code),
        ):
            for name, code in table.items():
                if code >= 1 << (16 * register.words):
                    yield f"{key}.{name.value}", code, "does not fit its register"
        for name, bit in self.status_bits.items():
            if bit >= 16 * self.input.status.words:
                yield f"status_bits.{name.value}", bit, "beyond the status register"


def load_table_map(path: Path) -> TableMap:
    """Read a map file; any problem raises BadInput naming the file, key and value."""
    table_map = load_toml(path, TableMap)
    for key, value, problem in table_map.inconsistencies():
        raise BadInput(f"{path}: {key}: {problem} (value: {value!r})")
    return table_map
