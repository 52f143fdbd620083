"""Run the emulator in-process: one rate table, its Modbus server and N north finders.

Everything lives on one asyncio loop in a daemon thread, sharing one `InstrumentClock`, so
the units read the very table the Modbus server serves. The bench uses this for `--emulate`,
the tests for conformance, `northbench emulate` to serve other processes. Every socket binds
127.0.0.1 only; the units are ptys.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TypeVar

import numpy as np

from bench.config.table_map import TableMap, load_table_map
from bench.defaults import FIXTURES
from bench.emulator.clock import InstrumentClock
from bench.emulator.modbus_server import TableServer, start_table_server
from bench.emulator.profile import UnitProfile, load_profile
from bench.emulator.table import TableSimulator
from bench.emulator.unit import EmulatedUnit
from bench.errors import BadInput
from protocol.closing import Closing
from protocol.messages import SERIAL_SIZE

DEFAULT_TABLE_MAP = FIXTURES / "tables" / "default.toml"
DEFAULT_PROFILE = FIXTURES / "units" / "good.toml"
DEFAULT_LATITUDE_DEG = 31.2
START_TIMEOUT_S = 10.0

T = TypeVar("T")


@dataclass(frozen=True)
class UnitEndpoint:
    """Where the bench finds one emulated unit."""

    slot: int
    port: str
    serial: str


class EmulatorHandle(Closing):
    """A running emulator. Stop it with `stop()` or use it as a context manager.

    `units` and `table` are the live objects, for tests that need the truth or want to press
    the emergency stop; they belong to the emulator's loop, so change them through `call()`.
    """

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        thread: threading.Thread,
        clock: InstrumentClock,
        table: TableSimulator,
        server: TableServer,
        units: list[EmulatedUnit],
        seed: int,
    ):
        self._loop = loop
        self._thread = thread
        self.clock = clock
        self.table = table
        self._server = server
        self.units = units
        self.seed = seed
        self._stopped = False

    @property
    def time_scale(self) -> float:
        return self.clock.time_scale

    @property
    def table_url(self) -> str:
        return self._server.url

    @property
    def unit_ports(self) -> list[str]:
        return [unit.port for unit in self.units]

    def endpoints(self) -> list[UnitEndpoint]:
        return [UnitEndpoint(i, unit.port, unit.serial) for i, unit in enumerate(self.units)]

    def describe(self) -> dict[str, object]:
        """The endpoints as one JSON-ready object (what `northbench emulate` prints)."""
        return {
            "units": [vars(endpoint) for endpoint in self.endpoints()],
            "table": self.table_url,
            "time_scale": self.time_scale,
            "seed": self.seed,
        }

    def call(self, function: Callable[..., T], *args: object) -> T:
        """Run `function(*args)` on the emulator's loop and return its result."""

        async def run() -> T:
            return function(*args)

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(START_TIMEOUT_S)

    def close(self) -> None:
        """The context manager's way out: the same as `stop`."""
        self.stop()

    def stop(self) -> None:
        """Close the units and the server, end the loop's thread. Safe to call twice."""
        if self._stopped:
            return
        self._stopped = True

        async def teardown() -> None:
            for unit in self.units:
                unit.close()
            await self._server.stop()

        try:
            asyncio.run_coroutine_threadsafe(teardown(), self._loop).result(START_TIMEOUT_S)
        finally:
            _end_loop(self._loop, self._thread)


def _end_loop(loop: asyncio.AbstractEventLoop, thread: threading.Thread) -> None:
    loop.call_soon_threadsafe(loop.stop)
    thread.join(START_TIMEOUT_S)
    loop.close()


def _profiles(given: Sequence[Path | UnitProfile] | Path | UnitProfile | None) -> list[UnitProfile]:
    if given is None:
        given = [DEFAULT_PROFILE]
    elif isinstance(given, Path | UnitProfile):
        given = [given]
    profiles = [p if isinstance(p, UnitProfile) else load_profile(Path(p)) for p in given]
    if not profiles:
        raise BadInput("the emulator needs at least one unit profile")
    return profiles


def _serials(profiles: list[UnitProfile]) -> list[str]:
    """Each unit's serial; a profile used for several slots gets the slot number appended."""
    names = [p.serial for p in profiles]
    return [
        f"{name[: SERIAL_SIZE - 3]}-{slot + 1:02d}" if names.count(name) > 1 else name
        for slot, name in enumerate(names)
    ]


def start_emulator(
    profiles: Sequence[Path | UnitProfile] | Path | UnitProfile | None = None,
    units: int | None = None,
    *,
    time_scale: float = 1.0,
    table: Literal["tcp", "rtu"] = "tcp",
    tcp_port: int = 0,
    seed: int = 0,
    north_offset_deg: float = 0.0,
    latitude_deg: float = DEFAULT_LATITUDE_DEG,
    dial_latitude_deg: float | None = None,
    slot_offsets: Sequence[float] | None = None,
    table_map: Path | TableMap = DEFAULT_TABLE_MAP,
    power_on: bool = True,
) -> EmulatorHandle:
    """Start the table and `units` north finders (default: one per profile; profiles repeat
    to fill the slots) and return once every endpoint exists.

    `latitude_deg` is the station's true latitude (the physics); a unit's panel dial reads
    `dial_latitude_deg`, else its profile's, else the true latitude. `slot_offsets` override
    the profiles' slot offsets. With `power_on` the dut_power coils are switched on at once,
    so the units boot at start. Bad input raises BadInput before anything starts.
    """
    chosen = _profiles(profiles)
    count = len(chosen) if units is None else units
    if count < 1:
        raise BadInput(f"--units must be at least 1, not {count}")
    chosen = [chosen[i % len(chosen)] for i in range(count)]
    if slot_offsets is not None and len(slot_offsets) != count:
        raise BadInput(f"{len(slot_offsets)} slot offsets given for {count} units")
    if table not in ("tcp", "rtu"):
        raise BadInput(f"table must be 'tcp' or 'rtu', not {table!r}")
    layout = table_map if isinstance(table_map, TableMap) else load_table_map(Path(table_map))
    if not time_scale > 0:
        raise BadInput(f"time scale must be positive, not {time_scale!r}")
    # Nothing runs yet: the simulator only holds state, and it knows its coil count.
    clock = InstrumentClock(time_scale)
    simulator = TableSimulator.from_map(clock, layout)
    per_slot = layout.coils is not None and layout.coils.per_slot
    coils = simulator.power_coils
    if per_slot and coils < count:
        raise BadInput(f"the table map has {coils} dut_power coils for {count} units")

    unit_seeds = np.random.SeedSequence(seed).spawn(count)
    serials = _serials(chosen)

    async def build() -> tuple[TableServer, list[EmulatedUnit]]:
        server = await start_table_server(simulator, layout, tcp_port=tcp_port, rtu=table == "rtu")
        emulated = [
            EmulatedUnit(
                profile,
                clock=clock,
                table=simulator,
                seed=unit_seeds[slot],
                latitude_deg=latitude_deg,
                north_offset_deg=north_offset_deg,
                slot_offset_deg=None if slot_offsets is None else slot_offsets[slot],
                dial_latitude_deg=dial_latitude_deg,
                power_coil=slot if per_slot else 0,
                serial=serials[slot],
            )
            for slot, profile in enumerate(chosen)
        ]
        for unit in emulated:
            unit.start()
        if power_on:
            for coil in range(coils):
                simulator.set_power(coil, True)
        return server, emulated

    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, name="northbench-emulator", daemon=True)
    thread.start()
    try:
        server, emulated = asyncio.run_coroutine_threadsafe(build(), loop).result(START_TIMEOUT_S)
    except OSError as exc:
        _end_loop(loop, thread)
        raise BadInput(f"cannot start the emulator: {exc}") from None
    except BaseException:
        _end_loop(loop, thread)
        raise
    return EmulatorHandle(loop, thread, clock, simulator, server, emulated, seed)
