"""Fixtures for the rate-table tests: a hand-driven clock and a server on a background loop.

The emulator's runner owns the loop in production; these tests only need a loop thread of
their own to serve a table while the synchronous driver talks to it from the test thread.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from bench.config.table_map import TableMap, load_table_map
from bench.emulator.clock import InstrumentClock
from bench.emulator.modbus_server import TableServer, start_table_server
from bench.emulator.table import TableSimulator

TABLES = Path(__file__).resolve().parents[2] / "fixtures" / "tables"


class ManualWall:
    """A wall clock that moves only when a test says so, for exact timing checks."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def wall() -> ManualWall:
    return ManualWall()


@pytest.fixture
def manual_clock(wall: ManualWall) -> InstrumentClock:
    """Instrument time equal to the manual wall (time scale 1)."""
    return InstrumentClock(1.0, wall=wall)


@pytest.fixture(scope="session")
def tables_dir() -> Path:
    return TABLES


@pytest.fixture(scope="session")
def default_map() -> TableMap:
    return load_table_map(TABLES / "default.toml")


@pytest.fixture(scope="session")
def azimuth_only_map() -> TableMap:
    return load_table_map(TABLES / "azimuth-only.toml")


@pytest.fixture(scope="module")
def loop() -> Iterator[asyncio.AbstractEventLoop]:
    """An asyncio loop running in a daemon thread for the duration of a test module."""
    event_loop = asyncio.new_event_loop()
    thread = threading.Thread(target=event_loop.run_forever, daemon=True)
    thread.start()
    yield event_loop
    event_loop.call_soon_threadsafe(event_loop.stop)
    thread.join(timeout=5)
    event_loop.close()


ServeTable = Callable[..., TableServer]


@pytest.fixture
def serve(loop: asyncio.AbstractEventLoop) -> Iterator[ServeTable]:
    """`serve(sim, table_map, **options)` starts a server on the loop; all stop afterwards."""
    servers: list[TableServer] = []

    def start(sim: TableSimulator, table_map: TableMap, **options: object) -> TableServer:
        future = asyncio.run_coroutine_threadsafe(
            start_table_server(sim, table_map, **options), loop
        )
        servers.append(future.result(timeout=5))
        return servers[-1]

    yield start
    for server in servers:
        asyncio.run_coroutine_threadsafe(server.stop(), loop).result(timeout=5)
