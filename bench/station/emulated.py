"""`northbench station --emulate`: one emulated table with its units for every run.

The emulator is a `northbench emulate` process of its own (own session, output in a file),
so that it outlives single runs, is the same table for every slot and every run, and keeps
serving a run whose station server was killed. The runs get a station file that points at
its endpoints, written with tomli-w.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from bench.config.station import Station
from bench.emulator.profile import load_profile
from bench.emulator.runner import DEFAULT_PROFILE
from bench.errors import BadInput

START_TIMEOUT_S = 30.0


@dataclass
class EmulatorProcess:
    pid: int
    endpoints: dict

    @property
    def ports(self) -> list[str]:
        return [unit["port"] for unit in self.endpoints["units"]]

    @property
    def table_url(self) -> str:
        return str(self.endpoints["table"])

    def stop(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pid, signal.SIGTERM)


def start_emulator_process(
    station: Station, profiles: Sequence[Path], units: int, folder: Path
) -> EmulatorProcess:
    """Start `northbench emulate` for this station (its map, latitude, north offset, time
    scale) and wait for its endpoints."""
    chosen = list(profiles) or [DEFAULT_PROFILE]
    count = max(units, len(chosen))
    # The bench computes the truth with each slot's offset: the station file must carry the
    # same offsets the emulated units stand at, so they are given to both.
    offsets = [load_profile(chosen[i % len(chosen)]).slot_offset_deg for i in range(count)]
    output = folder / "emulator.jsonl"
    command = [sys.executable, "-m", "bench.cli", "emulate", "--units", str(count)]
    for profile in chosen:
        command += ["--profile", str(profile)]
    command += [
        f"--time-scale={station.time_scale}",
        f"--north-offset={station.table.north_offset_deg}",
        f"--latitude={station.latitude_deg}",
        f"--table-map={station.table.map}",
        f"--slot-offsets={','.join(str(o) for o in offsets)}",
    ]
    with output.open("wb") as out, (folder / "emulator.log").open("wb") as err:
        child = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=out, stderr=err, start_new_session=True
        )
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        text = output.read_text(encoding="utf-8")
        if text.endswith("\n"):
            return EmulatorProcess(child.pid, {**json.loads(text), "slot_offsets": offsets})
        if child.poll() is not None:
            problem = (folder / "emulator.log").read_text(encoding="utf-8").strip()
            raise BadInput(f"--emulate: the emulator did not start: {problem}")
        time.sleep(0.05)
    child.kill()
    raise BadInput(f"--emulate: the emulator gave no endpoints within {START_TIMEOUT_S:g} s")


def write_emulated_station(station: Station, emulator: EmulatorProcess, path: Path) -> Path:
    """The station with the emulator's ptys and table URL in place, as a station file."""
    data = station.model_dump(by_alias=True, mode="json")
    template = data["units"][0]
    data["units"] = [
        {**template, "slot": slot, "port": port, "slot_offset_deg": offset}
        for slot, (port, offset) in enumerate(
            zip(emulator.ports, emulator.endpoints["slot_offsets"], strict=True)
        )
    ]
    for unit in data["units"]:
        if unit.get("reconnect_port") is None:
            unit.pop("reconnect_port", None)
    data["table"]["url"] = emulator.table_url
    data["table"]["map"] = str(Path(station.table.map).resolve())
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path
