"""A real `northbench station --emulate` process for the tests, and what they read back:
the emulated table over Modbus, the run folders, the processes to clean up."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from bench.config.table_map import load_table_map
from bench.drivers.ratetable import RateTable, TableStatus
from bench.station.runs import FollowedRun, run_folders

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
QUICK = FIXTURES / "plans" / "quick.toml"
ACCEPTANCE = FIXTURES / "plans" / "acceptance.toml"
UNITS = FIXTURES / "units"
SCREENSHOTS = ROOT / "reports" / "screenshots"


@dataclass
class StationProcess:
    process: subprocess.Popen[str]
    url: str
    out: Path
    emulator: dict
    token: str | None = None
    extra_pids: list[int] = field(default_factory=list)

    def table_status(self) -> TableStatus:
        """The emulated table's own status word, read over Modbus as the bench reads it."""
        table = RateTable(
            self.emulator["table"], load_table_map(FIXTURES / "tables" / "default.toml")
        )
        table.connect()
        try:
            return table.status()
        finally:
            table.close()

    def post(self, action: str, **fields: str) -> tuple[int, dict]:
        data = urllib.parse.urlencode(fields).encode()
        try:
            with urllib.request.urlopen(self.url + action.lstrip("/"), data, timeout=10) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as error:
            return error.code, json.loads(error.read())

    def get(self, path: str) -> tuple[int, bytes]:
        try:
            with urllib.request.urlopen(self.url + path.lstrip("/"), timeout=10) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as error:
            return error.code, error.read()

    def runs(self) -> list[FollowedRun]:
        found = []
        for folder in run_folders(self.out):
            run = FollowedRun(folder / "journal.jsonl")
            run.poll()
            found.append(run)
        return found

    def report(self, timeout_s: float = 60.0, until: Callable[[dict], bool] | None = None) -> dict:
        """The newest run's report.json, once written (and, with `until`, once it says so:
        a resumed run rewrites the report its interruption wrote)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            reports = sorted(self.out.glob("*/*/report.json"), key=lambda p: p.parent.name)
            if reports:
                with contextlib.suppress(json.JSONDecodeError):
                    report = json.loads(reports[-1].read_text())
                    if until is None or until(report):
                        return report
            time.sleep(0.1)
        raise AssertionError("no report.json was written")


def start_station(out: Path, *args: str, emulator: bool = True) -> StationProcess:
    command = [sys.executable, "-m", "bench.cli", "station", "--out", str(out), *args]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    line = process.stdout.readline() if process.stdout else ""
    if not line:
        process.wait(10)
        raise AssertionError(f"northbench station did not start: {process.stderr.read()}")
    started = json.loads(line)
    return StationProcess(
        process, started["url"], out, started.get("emulator", {}), started.get("token")
    )


def stop_station(station: StationProcess) -> None:
    """The server, its emulator and any run still going: each by its own process id."""
    if station.process.poll() is None:
        station.process.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            station.process.wait(10)
    pids = [run.pid for run in station.runs() if run.pid]
    pids += [station.emulator.get("pid"), *station.extra_pids]
    for pid in pids:
        if pid:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGKILL)
    if station.process.poll() is None:
        station.process.kill()
    station.process.wait(10)
    for stream in (station.process.stdout, station.process.stderr):
        if stream:
            stream.close()


@contextlib.contextmanager
def running_station(out: Path, *args: str) -> Iterator[StationProcess]:
    station = start_station(out, *args)
    try:
        yield station
    finally:
        stop_station(station)


def emulated(*profiles: str, time_scale: int = 1000, plan: Path = QUICK) -> list[str]:
    args = ["--emulate", f"--time-scale={time_scale}", f"--plan={plan}"]
    for name in profiles:
        args.append(f"--profile={UNITS / name}.toml")
    return args


def emulator_station_with_prompts(path: Path, prompts: str) -> Path:
    """The emulator's station file with operator prompts added (its map made absolute)."""
    text = (FIXTURES / "stations" / "emulator.toml").read_text()
    text = text.replace('map = "../tables/default.toml"', f'map = "{FIXTURES}/tables/default.toml"')
    path.write_text(text + "\n" + prompts)
    return path


def patient_profile(folder: Path) -> Path:
    """The good unit, but one that does not power itself off after 30 idle minutes: at a
    time scale of 300 those are 6 wall seconds, less than a test spends between two runs."""
    text = (UNITS / "good.toml").read_text()
    path = folder / "good-patient.toml"
    path.write_text(text.replace("idle_power_off_s = 1800.0", "idle_power_off_s = 1e6"))
    return path
