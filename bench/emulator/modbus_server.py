"""Serve a TableSimulator over Modbus TCP (127.0.0.1) or RTU (a pty), through a TableMap.

pymodbus 3.16's SimDevice keeps the register words; its `action` coroutine runs before every
read and write. On a read the action fills the words from the simulator at that instant; on
a write it decodes the words being written and hands them to the simulator, setpoints first
and the command last, so that one request writing targets and GO together moves to the new
targets. Registers, coils and values outside the map are refused with a Modbus exception.
"""

from __future__ import annotations

import asyncio
import os
import tty
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from bench.config.table_map import Command, Mode, Register, TableMap
from bench.emulator.table import TableSimulator, valid_slew

_COIL_FUNCTIONS = (1, 5, 15)
_DISCRETE_INPUT_FUNCTIONS = (2,)
_HOLDING_READS = (3, 23)  # 23's read half; 6 and 16 read back only to echo the write
_INPUT_READS = (4,)


def _axis_of_target(name: str) -> str:
    """`target_pitch_deg` -> `pitch`."""
    return name.removeprefix("target_").removesuffix("_deg")


class TableRegisters:
    """The register view of one simulated table, as the map lays it out."""

    def __init__(self, sim: TableSimulator, table_map: TableMap):
        self._sim = sim
        self._map = table_map
        addresses = table_map.coils.addresses if table_map.coils else ()
        self._coil_index = {address: i for i, address in enumerate(addresses)}

    def device(self, device_id: int) -> SimDevice:
        """A pymodbus device with one block per table: coils, discrete inputs, holding, input."""

        def words(registers: dict[str, Register]) -> list[SimData]:
            return [
                SimData(address=reg.address, count=reg.words, datatype=DataType.REGISTERS)
                for reg in registers.values()
            ]

        # pymodbus needs a non-empty coil block; a table without coils refuses every access.
        coils = [
            SimData(address=address, values=[False], datatype=DataType.BITS)
            for address in self._coil_index or (0,)
        ]
        # pymodbus needs a non-empty discrete-input block; the action refuses every access.
        discrete = [SimData(address=0, values=[False], datatype=DataType.BITS)]
        blocks = (coils, discrete, words(self._map.holding.fields), words(self._map.input.fields))
        return SimDevice(id=device_id, simdata=blocks, action=self.on_access)

    async def on_access(
        self,
        function_code: int,
        start: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """pymodbus's hook, before every request: `registers` is the whole block from `start`."""
        if function_code in _DISCRETE_INPUT_FUNCTIONS:
            return ExcCodes.ILLEGAL_ADDRESS
        if function_code in _COIL_FUNCTIONS:
            if not self._coil_index:
                return ExcCodes.ILLEGAL_ADDRESS
            if values is not None:
                return self._write_coils(address, [bool(v) for v in values])
            self._fill_coils(start, registers)
        elif values is not None:
            return self._write_holding(start, address, [int(v) for v in values], registers)
        elif function_code in _HOLDING_READS:
            self._fill_holding(start, registers)
        elif function_code in _INPUT_READS:
            self._fill_input(start, registers)
        return None

    # --- coils: the block's words hold 16 coils each, from coil 16 * start ---

    def _write_coils(self, address: int, bits: list[bool]) -> ExcCodes | None:
        coils = [self._coil_index.get(address + i) for i in range(len(bits))]
        if None in coils:
            return ExcCodes.ILLEGAL_ADDRESS
        for coil, on in zip(coils, bits, strict=True):
            self._sim.set_power(coil, on)
        return None

    def _fill_coils(self, start: int, registers: list[int]) -> None:
        for address, coil in self._coil_index.items():
            word, bit = address // 16 - start, address % 16
            if self._sim.power(coil):
                registers[word] |= 1 << bit
            else:
                registers[word] &= ~(1 << bit)

    # --- holding registers ---

    def _holding_values(self) -> dict[str, float]:
        sim = self._sim
        values = {f"target_{axis}_deg": sim.target(axis) for axis in sim.axes}
        values |= {
            "rate_dps": sim.rate_dps,
            "slew_dps": sim.slew_dps,
            "mode": self._map.modes.code(sim.mode),
            "command": 0,  # commands are taken the moment they are written
        }
        return values

    def _fill_holding(self, start: int, registers: list[int]) -> None:
        _store(self._map.holding.fields, self._holding_values(), start, registers)

    def _write_holding(
        self, start: int, address: int, written: list[int], registers: list[int]
    ) -> ExcCodes | None:
        """Check every value the request writes, then apply them all, the command last."""
        merged = list(registers)
        merged[address - start : address - start + len(written)] = written
        touched = range(address, address + len(written))
        changes: list[Callable[[], None]] = []
        command: Command | None = None
        for name, reg in self._map.holding.fields.items():
            if not any(a in touched for a in reg.addresses):
                continue
            value = reg.decode(merged[reg.address - start : reg.address - start + reg.words])
            if name == "command":
                command = self._map.commands.lookup(value) if value else None
                if value and command is None:
                    return ExcCodes.ILLEGAL_VALUE
            elif name == "mode":
                mode = self._map.modes.lookup(value)
                if mode is None:
                    return ExcCodes.ILLEGAL_VALUE
                changes.append(partial(self._sim.set_mode, Mode(mode)))
            elif name == "slew_dps":
                if not valid_slew(value):
                    return ExcCodes.ILLEGAL_VALUE
                changes.append(partial(self._sim.set_slew, float(value)))
            elif name == "rate_dps":
                changes.append(partial(self._sim.set_rate, float(value)))
            else:
                changes.append(partial(self._sim.set_target, _axis_of_target(name), float(value)))
        for change in changes:
            change()
        if command is not None:
            self._sim.execute(Command(command))
        return None

    # --- input registers ---

    def _fill_input(self, start: int, registers: list[int]) -> None:
        state = self._sim.state()
        count_register = self._map.input.move_count
        values = {
            "azimuth_deg": state.attitude.azimuth_deg,
            "pitch_deg": state.attitude.pitch_deg,
            "roll_deg": state.attitude.roll_deg,
            "azimuth_rate_dps": state.azimuth_rate_dps,
            "status": self._map.status_bits.encode(state.status),
            "fault_code": self._map.fault_codes.code(state.fault),
            # A counter wraps at its register's width, as on the real table.
            "move_count": state.move_count % (1 << (16 * count_register.words)),
        }
        _store(self._map.input.fields, values, start, registers)


def _store(
    fields: dict[str, Register], values: dict[str, float], start: int, registers: list[int]
) -> None:
    for name, reg in fields.items():
        registers[reg.address - start : reg.address - start + reg.words] = reg.encode(values[name])


class _NullModem:
    """Two ptys joined back to back on the loop, like a cable between two serial adapters.

    pymodbus's serial server opens a port by name, and so does the bench: one pty has only one
    named end, so the server gets one pty's end, the bench the other's, and the loop copies
    between the two masters. The slave fds stay open so a master never reads EIO.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self._loop = loop
        self._pairs = [os.openpty(), os.openpty()]
        for master, slave in self._pairs:
            tty.setraw(slave)
            os.set_blocking(master, False)
        (near, _), (far, _) = self._pairs
        loop.add_reader(near, self._copy, near, far)
        loop.add_reader(far, self._copy, far, near)

    @property
    def server_path(self) -> str:
        return os.ttyname(self._pairs[0][1])

    @property
    def bench_path(self) -> str:
        return os.ttyname(self._pairs[1][1])

    @staticmethod
    def _copy(source: int, sink: int) -> None:
        try:
            data = os.read(source, 4096)
            os.write(sink, data)
        except OSError:
            pass  # nothing to read, or nobody reading the other end: the line drops it

    def close(self) -> None:
        for master, slave in self._pairs:
            self._loop.remove_reader(master)
            os.close(master)
            os.close(slave)
        self._pairs = []  # closing twice is harmless


@dataclass
class TableServer:
    """A running server; `url` is what the bench's RateTable driver connects to."""

    url: str
    _server: ModbusTcpServer | ModbusSerialServer
    _modem: _NullModem | None = None

    async def stop(self) -> None:
        await self._server.shutdown()
        if self._modem is not None:
            self._modem.close()


async def start_table_server(
    sim: TableSimulator,
    table_map: TableMap,
    *,
    tcp_port: int = 0,
    rtu: bool = False,
    baudrate: int = 115200,
    device_id: int | None = None,
) -> TableServer:
    """Serve `sim` on the running loop: Modbus TCP on 127.0.0.1:`tcp_port` (0: any free
    port), or with `rtu` Modbus RTU on a pty. `device_id` defaults to the map's."""
    device = TableRegisters(sim, table_map).device(
        table_map.device_id if device_id is None else device_id
    )
    if rtu:
        modem = _NullModem(asyncio.get_running_loop())
        server = ModbusSerialServer(
            device, framer=FramerType.RTU, port=modem.server_path, baudrate=baudrate
        )
        await server.serve_forever(background=True)
        return TableServer(f"rtu://{modem.bench_path}?baudrate={baudrate}", server, modem)
    server = ModbusTcpServer(device, address=("127.0.0.1", tcp_port))
    await server.serve_forever(background=True)
    port = server.transport.sockets[0].getsockname()[1]
    return TableServer(f"tcp://127.0.0.1:{port}", server)
