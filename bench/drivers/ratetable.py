"""The bench's rate-table driver: pymodbus's synchronous client, driven only by a TableMap.

Every address, type, word order, scale, code and bit comes from the map (ICD part B is
fixtures/tables/default.toml), so another table is another map file. Durations the bench
gives are instrument time; `time_scale` turns them into wall time (1 on hardware, K against
an emulator running K times faster). Whatever goes wrong on the table or the link raises
TableError, one line naming the table's URL, after telling a moving table to stop.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.constants import ExcCodes
from pymodbus.exceptions import ConnectionException, ModbusException
from pymodbus.framer import FramerType
from pymodbus.pdu import ModbusPDU

from bench.angles import heading_deg, short_way
from bench.config.table_map import (
    AXES,
    Command,
    Fault,
    Mode,
    Register,
    StatusBit,
    TableAttitude,
    TableMap,
)
from bench.errors import BadInput
from bench.instruments import TableError
from protocol.closing import Closing

__all__ = ["RateTable", "TableAttitude", "TableError", "TableStatus"]

# pymodbus logs each failure itself; the driver reports it as one TableError line instead.
# A NullHandler keeps pymodbus off stderr unless the application configures logging.
logging.getLogger("pymodbus").addHandler(logging.NullHandler())

DEFAULT_TCP_PORT = 502
# STOP is what every abort relies on: worth a few more tries than any other command.
STOP_ATTEMPTS = 3
DEFAULT_BAUDRATE = 115200
MAX_READ_WORDS = 125  # Modbus limit for one read of registers

# Poll every 0.1 instrument second: 10 Hz on hardware, about 1 ms of wall time at a time
# scale of 100, so that a move ends at most one poll after the table reports IN_POSITION.
POLL_INSTRUMENT_S = 0.1
MIN_POLL_WALL_S = 0.002
# A move's default timeout: twice the travel at slew speed, plus this for the 0.5 s settle,
# acceleration on a real table and slack (instrument seconds).
MOVE_MARGIN_S = 10.0
# Round trips do not speed up with the time scale: every wait gets this much wall time more.
WALL_ALLOWANCE_S = 0.1


@dataclass(frozen=True)
class TableStatus:
    """The status word decoded, with the fault code and the move counter."""

    in_position: bool
    moving: bool
    fault: bool
    homed: bool
    estop: bool
    fault_code: int
    fault_name: Fault | None  # None: a code the map does not define
    move_count: int

    def describe_fault(self) -> str:
        name = self.fault_name.value.replace("_", " ") if self.fault_name else "unknown"
        estop = ", emergency stop" if self.estop else ""
        return f"fault code {self.fault_code} ({name}){estop}"


def _runs(fields: dict[str, Register]) -> list[list[tuple[str, Register]]]:
    """Registers grouped into runs of adjacent addresses, each read or written in one request.

    Gaps are never crossed: a table may refuse an address its map does not list.
    """
    runs: list[list[tuple[str, Register]]] = []
    for name, reg in sorted(fields.items(), key=lambda item: item[1].address):
        run = runs[-1] if runs else None
        if (
            run
            and run[-1][1].addresses.stop == reg.address
            and reg.addresses.stop - run[0][1].address <= MAX_READ_WORDS
        ):
            run.append((name, reg))
        else:
            runs.append([(name, reg)])
    return runs


class RateTable(Closing):
    """A rate table at `url`: `tcp://host:port` or `rtu:///dev/ttyX?baudrate=N`."""

    def __init__(
        self,
        url: str,
        table_map: TableMap,
        device_id: int | None = None,
        time_scale: float = 1.0,
        timeout_s: float = 1.0,
    ):
        if not time_scale > 0:
            raise BadInput(f"{url}: time scale must be positive, not {time_scale!r}")
        self.url = url
        self._map = table_map
        self._device_id = table_map.device_id if device_id is None else device_id
        self._time_scale = time_scale
        self._poll_wall_s = max(POLL_INSTRUMENT_S / time_scale, MIN_POLL_WALL_S)
        self._client = self._make_client(url, timeout_s)
        self._input_runs = _runs(table_map.input.fields)

    @staticmethod
    def _make_client(url: str, timeout_s: float) -> ModbusTcpClient | ModbusSerialClient:
        parts = urlsplit(url)
        usage = "expected tcp://host:port or rtu:///dev/ttyX?baudrate=N"
        try:
            query = parse_qs(parts.query, strict_parsing=bool(parts.query))
            if parts.scheme == "tcp" and parts.hostname and not parts.path and not query:
                port = parts.port or DEFAULT_TCP_PORT
                return ModbusTcpClient(parts.hostname, port=port, timeout=timeout_s, retries=1)
            if parts.scheme == "rtu" and parts.path and not parts.netloc:
                if set(query) - {"baudrate"}:
                    raise ValueError(f"unknown option {sorted(set(query) - {'baudrate'})}")
                baudrate = int(query.get("baudrate", [str(DEFAULT_BAUDRATE)])[-1])
                return ModbusSerialClient(
                    parts.path,
                    framer=FramerType.RTU,
                    baudrate=baudrate,
                    timeout=timeout_s,
                    retries=1,
                )
        except ValueError as exc:
            raise BadInput(f"{url}: bad rate-table URL: {exc}; {usage}") from None
        raise BadInput(f"{url}: bad rate-table URL; {usage}")

    # --- connection ---

    def connect(self) -> None:
        """Open the link and read the status once, so a silent table fails here."""
        if not self._client.connect():
            raise TableError(f"{self.url}: cannot connect to the rate table")
        self.status()

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> RateTable:
        """`with RateTable(...) as table:` connects on the way in (and closes on the way out)."""
        self.connect()
        return self

    def has_axis(self, name: str) -> bool:
        return self._map.has_axis(name)

    # --- motion ---

    def move_to(
        self, azimuth: float, pitch: float = 0.0, roll: float = 0.0, timeout_s: float | None = None
    ) -> TableAttitude:
        """Move to the angles (degrees) and wait until the table reports the move ended in
        position; return the angles it then reads, which are the bench's reference.

        `timeout_s` (instrument seconds) defaults to one computed from the travel and the
        table's slew. An axis the table lacks must be asked for 0 (level). The azimuth is
        sent in [0, 360).
        """
        wanted = {"azimuth": heading_deg(azimuth), "pitch": pitch, "roll": roll}
        for axis in AXES:
            if not self.has_axis(axis) and wanted[axis] != 0.0:
                raise BadInput(
                    f"{self.url}: the table has no {axis} axis; cannot move to "
                    f"{axis} {wanted[axis]:g} deg"
                )
        try:
            before = self._read_inputs()
            start = self._status_of(before)
            if start.fault:
                raise TableError(
                    f"{self.url}: table in fault before a move: {start.describe_fault()}"
                )
            if timeout_s is None:
                timeout_s = self._move_timeout(self._attitude_of(before), wanted)
            targets = {f"target_{axis}_deg": wanted[axis] for axis in self._map.axes.names}
            self._write_holding(targets | {"mode": self._map.modes.code(Mode.POSITION)})
            self._command(Command.GO)
            deadline = time.monotonic() + self._wall(timeout_s)
            while True:
                inputs = self._read_inputs()
                status = self._status_of(inputs)
                if status.fault or status.estop:
                    raise TableError(f"{self.url}: move failed: {status.describe_fault()}")
                if status.in_position and status.move_count != start.move_count:
                    # Read the angles again: a map whose angles and status lie in separate
                    # runs reads the angles first, so those of this poll may predate the
                    # in-position status by the time between two requests (mid-move
                    # under load). Read after it, they are the angles the table holds.
                    return self.read_attitude()
                if time.monotonic() > deadline:
                    raise TableError(
                        f"{self.url}: move to {self._describe(wanted)} not in position "
                        f"after {timeout_s:g} s"
                    )
                time.sleep(self._poll_wall_s)
        except BaseException:  # a fault, a timeout, Ctrl-C: a table left moving is unsafe
            self.stop()
            raise

    def start_rate(self, rate_dps: float) -> None:
        """Spin the azimuth axis at `rate_dps` until stop()."""
        try:
            self._write_holding({"rate_dps": rate_dps, "mode": self._map.modes.code(Mode.RATE)})
            self._command(Command.GO)
            status = self.status()
            if status.fault:
                raise TableError(
                    f"{self.url}: rate {rate_dps:g} deg/s refused: {status.describe_fault()}"
                )
        except TableError:
            self.stop()
            raise

    def stop(self) -> bool:
        """Stop and hold. Safe at any time, even after errors: never raises. A STOP lost on
        the link is sent again, up to STOP_ATTEMPTS times, until the table reads back not
        MOVING; False if it never did."""
        for _ in range(STOP_ATTEMPTS):
            try:
                self._command(Command.STOP)
                self._write_holding({"mode": self._map.modes.code(Mode.STOP)})
                if not self.status().moving:
                    return True
            except TableError:
                pass
        return False

    def clear_fault(self) -> TableStatus:
        """CLEAR_FAULT; TableError if the fault persists (e.g. the emergency stop is held)."""
        self._command(Command.CLEAR_FAULT)
        status = self.status()
        if status.fault:
            raise TableError(
                f"{self.url}: fault persists after CLEAR_FAULT: {status.describe_fault()}"
            )
        return status

    # --- reading ---

    def read_attitude(self) -> TableAttitude:
        return self._attitude_of(self._read_inputs())

    def status(self) -> TableStatus:
        return self._status_of(self._read_inputs())

    # --- unit power ---

    def set_unit_power(self, on: bool, slot: int | None = None) -> None:
        """Power the units (slot None: every coil). With a single dut_power coil any slot
        switches that coil, which powers every unit on the table."""
        for address in self._power_coils(slot):
            self._request(f"write coil {address}", self._client.write_coil, address, on)

    def unit_power(self, slot: int | None = None) -> bool:
        """True if the slot's coil (slot None: every coil) is on."""
        return all(
            self._request(f"read coil {address}", self._client.read_coils, address, count=1).bits[0]
            for address in self._power_coils(slot)
        )

    def _power_coils(self, slot: int | None) -> tuple[int, ...]:
        coils = self._map.coils
        if coils is None:
            raise BadInput(f"{self.url}: the table map has no dut_power coil")
        if slot is None or not coils.per_slot:
            return coils.addresses
        if not 0 <= slot < len(coils.addresses):
            raise BadInput(
                f"{self.url}: no power coil for slot {slot}; the map has {len(coils.addresses)}"
            )
        return (coils.addresses[slot],)

    # --- Modbus ---

    def _wall(self, instrument_s: float) -> float:
        return instrument_s / self._time_scale + WALL_ALLOWANCE_S

    def _move_timeout(self, now: TableAttitude, wanted: dict[str, float]) -> float:
        slew_dps = self._read_holding("slew_dps")
        travel = max(
            abs(short_way(now.azimuth_deg, wanted["azimuth"])),
            abs(wanted["pitch"] - now.pitch_deg),
            abs(wanted["roll"] - now.roll_deg),
        )
        return 2.0 * travel / slew_dps + MOVE_MARGIN_S

    def _command(self, command: Command) -> None:
        self._write_holding({"command": self._map.commands.code(command)})

    def _write_holding(self, values: dict[str, float]) -> None:
        """Write named holding registers, one request per run of adjacent addresses."""
        fields = self._map.holding.fields
        # Every value is encoded before the first write: one that does not fit writes nothing.
        words = {name: fields[name].encode(value) for name, value in values.items()}
        for run in _runs({name: fields[name] for name in values}):
            first, last = run[0][1].address, run[-1][1].addresses[-1]
            data = [word for name, _ in run for word in words[name]]
            if len(data) == 1:
                what = f"write holding {first}"
                self._request(what, self._client.write_register, first, data[0])
            else:
                what = f"write holding {first}..{last}"
                self._request(what, self._client.write_registers, first, data)

    def _read_holding(self, name: str) -> float:
        reg = self._map.holding.fields[name]
        read = self._client.read_holding_registers
        reply = self._request(f"read holding {reg.address}", read, reg.address, count=reg.words)
        return reg.decode(reply.registers)

    def _read_inputs(self) -> dict[str, float]:
        """Every input register by name, one request per run of adjacent addresses."""
        values: dict[str, float] = {}
        for run in self._input_runs:
            first = run[0][1].address
            count = run[-1][1].addresses.stop - first
            what = f"read input {first}..{first + count - 1}"
            reply = self._request(what, self._client.read_input_registers, first, count=count)
            for name, reg in run:
                offset = reg.address - first
                values[name] = reg.decode(reply.registers[offset : offset + reg.words])
        return values

    def _request(
        self, what: str, method: Callable[..., ModbusPDU], *args: object, **kwargs: object
    ) -> ModbusPDU:
        """One Modbus request; an exception reply, a lost link or no reply is a TableError."""
        try:
            reply = method(*args, device_id=self._device_id, **kwargs)
        except ConnectionException:
            raise TableError(f"{self.url}: {what}: link lost or refused") from None
        except ModbusException as exc:
            detail = exc.string.strip().splitlines()[0] if exc.string.strip() else "no reply"
            raise TableError(f"{self.url}: {what}: {detail}") from None
        except OSError as exc:
            raise TableError(f"{self.url}: {what}: {exc.strerror or exc}") from None
        if reply.isError():
            code = reply.exception_code
            name = ExcCodes(code).name if code in set(ExcCodes) else "unknown"
            raise TableError(f"{self.url}: {what}: Modbus exception {code} ({name})")
        return reply

    def _status_of(self, inputs: dict[str, float]) -> TableStatus:
        bits = self._map.status_bits.decode(int(inputs["status"]))
        code = int(inputs["fault_code"])
        return TableStatus(
            in_position=StatusBit.IN_POSITION in bits,
            moving=StatusBit.MOVING in bits,
            fault=StatusBit.FAULT in bits,
            homed=StatusBit.HOMED in bits,
            estop=StatusBit.ESTOP in bits,
            fault_code=code,
            fault_name=self._map.fault_codes.lookup(code),
            move_count=int(inputs["move_count"]),
        )

    @staticmethod
    def _attitude_of(inputs: dict[str, float]) -> TableAttitude:
        return TableAttitude(
            float(inputs["azimuth_deg"]),
            float(inputs.get("pitch_deg", 0.0)),
            float(inputs.get("roll_deg", 0.0)),
        )

    @staticmethod
    def _describe(wanted: dict[str, float]) -> str:
        return "/".join(f"{wanted[axis]:g}" for axis in AXES) + " deg"
