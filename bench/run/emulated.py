"""`--emulate`: the in-process emulator, started for the station and pointed at by it."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING

from bench.config.station import Station
from bench.config.table_map import TableMap

if TYPE_CHECKING:
    from bench.emulator.runner import EmulatorHandle
    from bench.run.session import RunOptions


@contextlib.contextmanager
def started_emulator(
    options: RunOptions, station: Station, table_map: TableMap | None = None
) -> Iterator[EmulatorHandle]:
    """The in-process emulator for this station: its table map (`table_map` if the caller
    has read it already), latitude and north offset."""
    from bench.emulator.runner import start_emulator

    handle = start_emulator(
        profiles=options.profiles or None,  # None: the emulator's default profile
        units=options.units,
        time_scale=station.time_scale,
        seed=options.seed,
        north_offset_deg=station.table.north_offset_deg,
        latitude_deg=station.latitude_deg,
        table_map=table_map or station.table.map,
    )
    try:
        yield handle
    finally:
        handle.stop()


def pointed_at(station: Station, handle: EmulatorHandle) -> Station:
    """The station with the emulated units' ptys and the emulated table's URL in place."""
    data = station.model_dump(by_alias=True)
    template = data["units"][0]
    data["units"] = [
        {
            **template,
            "slot": slot,
            "port": unit.port,
            "baudrate": unit.profile.baudrate,
            "slot_offset_deg": unit.slot_offset_deg,
        }
        for slot, unit in enumerate(handle.units)
    ]
    data["table"]["url"] = handle.table_url
    return Station.model_validate(data)


@contextlib.contextmanager
def emulator_for(options: RunOptions, station: Station, table_map: TableMap) -> Iterator[Station]:
    """With --emulate, the station points at the emulator: the one given in the options
    (kept running, so a unit keeps what a previous session wrote to it) or a new one on
    `table_map`, the station's map as the bench read it."""
    if not options.emulate:
        yield station
    elif options.emulator is not None:
        yield pointed_at(station, options.emulator)
    else:
        with started_emulator(options, station, table_map) as handle:
            yield pointed_at(station, handle)
