"""The station file: where the bench finds the rate table and the units, and where it stands.

A station is the fixed part of a test set-up (site latitude, surveyed north offset of the
table's zero, which serial port each slot's unit is on). Its file is TOML:

    schema = "northbench.station/1"
    name = "lab 2"
    latitude_deg = 39.98
    time_scale = 1.0                # instrument seconds per wall second: 1 for hardware
    [table]
    url = "tcp://192.168.10.20:502" # or "rtu:///dev/ttyUSB4?baudrate=19200"
    device_id = 1
    map = "../tables/default.toml"  # relative to this file
    north_offset_deg = 127.34
    [[units]]                       # one per slot, in increasing slot order
    port = "/dev/ttyUSB0"           # a device path or any pyserial URL
    baudrate = 115200
    slot = 0
    slot_offset_deg = 0.0
    seating_sigma_deg = 0.002       # optional: the fixture's seating, 1-sigma (the default)
    [[prompts]]                     # optional: what the operator does by hand, and when
    when = "before_first_move"
    text = "Mount the units and close the cover"

Command-line options may replace the ports, the table URL, the latitude, the north offset and
the time scale for one run (`with_overrides`); the result is validated like the file.
"""

from __future__ import annotations

import pkgutil
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import parse_qsl, urlsplit

import serial.urlhandler
from pydantic import AfterValidator, Field, ValidationError, field_validator
from pydantic_core import PydanticCustomError

from bench.config.loader import Heading, StrictModel, load_toml
from bench.config.prompts import Prompt
from bench.errors import BadInput

MODBUS_TCP_PORT = 502
"""ICD part B: Modbus TCP, port 502, unless the URL names another."""

# The URL schemes pyserial's serial_for_url understands (loop://, socket://, rfc2217://, ...),
# read from the installed pyserial so that the list cannot go stale.
PYSERIAL_SCHEMES = frozenset(
    module.name.removeprefix("protocol_")
    for module in pkgutil.iter_modules(serial.urlhandler.__path__)
    if module.name.startswith("protocol_")
)
_WINDOWS_PORT = re.compile(r"COM[1-9][0-9]*|\\\\\.\\COM[1-9][0-9]*")


@dataclass(frozen=True)
class TableEndpoint:
    """A parsed table URL: Modbus TCP (`host`, `port`) or Modbus RTU (`device`, `baudrate`)."""

    transport: Literal["tcp", "rtu"]
    host: str = ""
    port: int = 0
    device: str = ""
    baudrate: int = 0


def parse_table_url(url: str) -> TableEndpoint:
    """`tcp://host[:port]` or `rtu:///dev/ttyX?baudrate=N`; ValueError says what is wrong."""
    if any(not char.isprintable() or char.isspace() for char in url):
        raise ValueError("contains spaces or control characters")
    parts = urlsplit(url)
    if parts.scheme == "tcp":
        try:
            port = parts.port
        except ValueError:
            raise ValueError("port must be a number from 0 to 65535") from None
        if not parts.hostname or parts.username or parts.path not in ("", "/"):
            raise ValueError("must look like tcp://host:port")
        if parts.query or parts.fragment:
            raise ValueError("a tcp URL takes no ?query or #fragment")
        return TableEndpoint(
            "tcp", host=parts.hostname, port=MODBUS_TCP_PORT if port is None else port
        )
    if parts.scheme == "rtu":
        if parts.netloc or not parts.path.startswith("/") or parts.fragment:
            raise ValueError("must look like rtu:///dev/ttyX?baudrate=N")
        query = parse_qsl(parts.query, keep_blank_values=True)
        if [key for key, _ in query] != ["baudrate"] or not query[0][1].isdigit():
            raise ValueError("an rtu URL needs exactly ?baudrate=N")
        baudrate = int(query[0][1])
        if baudrate <= 0:
            raise ValueError("baudrate must be positive")
        return TableEndpoint("rtu", device=parts.path, baudrate=baudrate)
    raise ValueError("must start with tcp:// or rtu://")


def _check_table_url(url: str) -> str:
    try:
        parse_table_url(url)
    except ValueError as exc:
        raise PydanticCustomError("table_url", "table URL {reason}", {"reason": str(exc)}) from None
    return url


def _check_serial_port(port: str) -> str:
    """A device path (/dev/ttyUSB0, COM3) or a URL that pyserial's serial_for_url opens."""
    scheme, separator, _ = port.partition("://")
    if any(not char.isprintable() or char.isspace() for char in port):
        reason = "contains spaces or control characters"
    elif separator:
        if scheme in PYSERIAL_SCHEMES:
            return port
        reason = f"is not a pyserial URL scheme (known: {', '.join(sorted(PYSERIAL_SCHEMES))})"
    elif port.startswith("/") or _WINDOWS_PORT.fullmatch(port):
        return port
    else:
        reason = "must be an absolute device path, COMn or a pyserial URL"
    raise PydanticCustomError("serial_port", "serial port {reason}", {"reason": reason})


TableUrl = Annotated[str, AfterValidator(_check_table_url)]
SerialPort = Annotated[str, AfterValidator(_check_serial_port)]


class TableSection(StrictModel):
    url: TableUrl
    device_id: int = Field(default=1, ge=1, le=247)
    # Written as a string; load_station resolves it against the station file's folder.
    map: Annotated[Path, Field(strict=False)]
    north_offset_deg: Heading
    """Surveyed true azimuth of the table's zero."""

    @property
    def endpoint(self) -> TableEndpoint:
        return parse_table_url(self.url)


class UnitSlot(StrictModel):
    port: SerialPort
    # The ICD: "the bench takes any pyserial URL and baud rate" (the unit itself knows
    # 38400, 115200 and 921600), so any positive rate is accepted.
    baudrate: int = Field(default=115200, gt=0)
    slot: int = Field(ge=0)
    slot_offset_deg: Heading = 0.0
    """The unit's turn about the platform's z axis on this slot."""
    seating_sigma_deg: float = Field(default=0.002, ge=0, allow_inf_nan=False)
    """Standard uncertainty of the case's azimuth as seated in this slot's fixture: a
    type B term of the calibration's mu (bench.calibration_noise)."""
    reconnect_port: SerialPort | None = None
    """Where the unit's adapter may reappear after a disconnect, if not at `port`."""


class Station(StrictModel):
    schema_: Literal["northbench.station/1"] = Field(alias="schema")
    name: str = Field(min_length=1)
    latitude_deg: float = Field(ge=-80, le=80)
    time_scale: float = Field(default=1.0, gt=0, allow_inf_nan=False)
    table: TableSection
    units: list[UnitSlot] = Field(min_length=1)
    # What the operator is asked to do by hand (optional; see bench.config.prompts).
    prompts: list[Prompt] = Field(default_factory=list)

    @field_validator("units")
    @classmethod
    def _slots_increase(cls, units: list[UnitSlot]) -> list[UnitSlot]:
        # One order for everything: the file, the --instrument options and the report.
        slots = [unit.slot for unit in units]
        if slots != sorted(set(slots)):
            raise PydanticCustomError(
                "slot_order",
                "slots must be distinct and listed in increasing order {slots}",
                {"slots": slots},
            )
        return units

    def with_map(self, map_path: Path) -> Station:
        """This station with its table map at `map_path` (resolved, or a run folder's copy)."""
        return self.model_copy(update={"table": self.table.model_copy(update={"map": map_path})})


def load_station(path: Path) -> Station:
    """Read and validate a station file; the table map must exist (relative to the file)."""
    station = load_toml(path, Station)
    map_path = path.parent / station.table.map
    if not map_path.is_file():
        raise BadInput(
            f"{path}: table.map: no such file {str(map_path)!r} (value: {str(station.table.map)!r})"
        )
    return station.with_map(map_path)


# Which command-line option set the value at an error's location in the station.
_OPTION_OF_FIELD = {
    ("latitude_deg",): "--latitude",
    ("time_scale",): "--time-scale",
    ("table", "url"): "--table",
    ("table", "north_offset_deg"): "--north-offset",
    ("units",): "--instrument",
}


def _number(option: str, value: float | str) -> float | str:
    """The option's text as a float, so that the model range-checks it like the file's value."""
    if not isinstance(value, str):
        return value
    try:
        return float(value)
    except ValueError:
        raise BadInput(f"{option}: not a number (value: {value!r})") from None


def with_overrides(
    station: Station,
    *,
    instruments: Sequence[str] = (),
    table: str | None = None,
    latitude: float | str | None = None,
    north_offset: float | str | None = None,
    time_scale: float | str | None = None,
) -> Station:
    """A new, validated Station with the command-line options applied.

    `instruments` is the repeated `--instrument URL`: one per unit slot, in slot order. Numbers
    may be given as the option's text. Errors name the option and its value.
    """
    data: dict[str, Any] = station.model_dump(by_alias=True)
    if instruments:
        if len(instruments) != len(station.units):
            raise BadInput(
                f"--instrument: given {len(instruments)} times for {len(station.units)} "
                f"unit slot(s), one per slot (value: {list(instruments)!r})"
            )
        for unit, port in zip(data["units"], instruments, strict=True):
            unit["port"] = port
    if table is not None:
        data["table"]["url"] = table
    if latitude is not None:
        data["latitude_deg"] = _number("--latitude", latitude)
    if north_offset is not None:
        data["table"]["north_offset_deg"] = _number("--north-offset", north_offset)
    if time_scale is not None:
        data["time_scale"] = _number("--time-scale", time_scale)
    try:
        return Station.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        option = next(
            (opt for loc, opt in _OPTION_OF_FIELD.items() if first["loc"][: len(loc)] == loc),
            "command line",
        )
        raise BadInput(f"{option}: {first['msg']} (value: {first['input']!r})") from None
