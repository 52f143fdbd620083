"""Emulator performance: four units on one table at increasing time scales.

For each time scale, `northbench emulate --units 4` runs in a process of its own, so that its
CPU use is measured apart from the host's links. With every link open the units are powered
through the dut_power coil and the host times the A.5 events with its own clock (SPIN_UP at
10 s, READY at 60 s, a 50 s sampling window, the automatic result at 166.5 s with the default
timings). Then all four units measure back to back (10 s per position, 26.5 s each) for a few
wall seconds, and each measurement's SAMPLING_A-to-RESULT interval is timed the same way.

Per scale (medians over the repeats): the worst relative timing error while booting, the
p95 and worst under load, the emulator process's CPU share (CPU seconds per wall second,
1.0 = one core, measured in 10 ms ticks) over the whole run and under load alone, and the
measurements per wall second the four units complete. The host's own latency (its links'
reader threads) is part of every timing error, as it is for the bench. The largest scale up
to which every worst timing error stays within 5 % is `sustained_time_scale`.

Run: .venv/bin/python benchmarks/emulator_perf.py [--scales 30 100 ...] [--repeats N]
Writes reports/perf/emulator.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from pymodbus.client import ModbusTcpClient

from protocol.frame import Frame
from protocol.link import EventRecord, Link
from protocol.messages import Measure, ResultEvent, State, StateChange

OUTPUT = Path(__file__).resolve().parents[1] / "reports" / "perf" / "emulator.json"
UNITS = 4
TOLERANCE = 0.05
LOAD_WALL_S = 2.0
LOAD_SAMPLE_MS = 10_000
# The default profile's timings, instrument seconds after power-on (ICD A.5).
BOOT_MARKS = {"SPIN_UP": 10.0, "READY": 60.0, "RESULT": 166.5}
WINDOW_S = 50.0
MEASUREMENT_S = 2 * LOAD_SAMPLE_MS / 1000 + 6.0 + 0.5


def _cpu_s(pid: int) -> float:
    """User plus system CPU seconds of a process, from Linux's /proc (clock ticks)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _first(records: list[EventRecord], state: State) -> float:
    return next(
        r.received_at
        for r in records
        if isinstance(r.message, StateChange) and r.message.state == state
    )


def _boot_errors(records: list[EventRecord], powered_at: float, scale: float) -> list[float]:
    """Relative errors of the power-on events, as timed by the host."""
    result = next(r.received_at for r in records if isinstance(r.message, ResultEvent))
    seen = {"SPIN_UP": _first(records, State.SPIN_UP), "READY": _first(records, State.READY)}
    seen["RESULT"] = result
    errors = [
        ((seen[mark] - powered_at) * scale - nominal) / nominal
        for mark, nominal in BOOT_MARKS.items()
    ]
    window = (_first(records, State.INDEXING) - _first(records, State.SAMPLING_A)) * scale
    return [*errors, (window - WINDOW_S) / WINDOW_S]


def _measure_back_to_back(link: Link, until: float, scale: float, errors: list[float]) -> None:
    """MEASURE again and again; time each SAMPLING_A-to-RESULT interval on the host."""
    while time.monotonic() < until:
        cursor = link.event_cursor()
        ref = link.exchange(Measure(LOAD_SAMPLE_MS)).seq

        def answers(event: object, frame: Frame, ref: int = ref) -> bool:
            return isinstance(event, ResultEvent) and frame.ref == ref

        done = link.wait_for_event(answers, timeout_s=10.0, since=cursor)
        started = _first(link.events_since(cursor), State.SAMPLING_A)
        errors.append(((done.received_at - started) * scale - MEASUREMENT_S) / MEASUREMENT_S)


def run_once(scale: float, seed: int) -> dict[str, float]:
    command = [sys.executable, "-m", "bench.emulator.cli", "--units", str(UNITS)]
    command += ["--time-scale", str(scale), "--seed", str(seed)]
    emulator = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        endpoints = json.loads(emulator.stdout.readline())
        host, port = endpoints["table"].removeprefix("tcp://").split(":")
        table = ModbusTcpClient(host, port=int(port))
        table.connect()
        table.write_coil(0, False, device_id=1)
        links = [Link(unit["port"]) for unit in endpoints["units"]]
        try:
            cpu0, wall0 = _cpu_s(emulator.pid), time.monotonic()
            table.write_coil(0, True, device_id=1)
            powered_at = (wall0 + time.monotonic()) / 2  # the coil switched during the write
            for link in links:
                link.wait_for_event(
                    lambda event, frame: isinstance(event, ResultEvent),
                    timeout_s=3 * BOOT_MARKS["RESULT"] / scale + 5.0,
                    since=0,
                )
            cpu1, wall1 = _cpu_s(emulator.pid), time.monotonic()
            boot = [
                e for link in links for e in _boot_errors(link.events_since(0), powered_at, scale)
            ]
            load: list[float] = []
            until = time.monotonic() + LOAD_WALL_S
            workers = [
                threading.Thread(target=_measure_back_to_back, args=(link, until, scale, load))
                for link in links
            ]
            for worker in workers:
                worker.start()
            for worker in workers:
                worker.join()
            cpu2, wall2 = _cpu_s(emulator.pid), time.monotonic()
        finally:
            for link in links:
                link.close()
            table.close()
    finally:
        emulator.terminate()
        emulator.wait(10)
    boot_errors, load_errors = np.abs(boot), np.abs(load)
    return {
        "boot_max_timing_error": float(boot_errors.max()),
        "load_p95_timing_error": float(np.percentile(load_errors, 95)),
        "load_max_timing_error": float(load_errors.max()),
        "max_timing_error": float(max(boot_errors.max(), load_errors.max())),
        "cpu_share": (cpu2 - cpu0) / (wall2 - wall0),
        "load_cpu_share": (cpu2 - cpu1) / (wall2 - wall1),
        "load_measurements_per_wall_s": len(load) / (wall2 - wall1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scales", type=float, nargs="+", default=[30, 100, 300, 1000, 3000, 10000]
    )
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for scale in args.scales:
        runs = [run_once(scale, seed) for seed in range(args.repeats)]
        row = {"time_scale": scale, "repeats": args.repeats}
        row |= {key: statistics.median(run[key] for run in runs) for key in runs[0]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    holding = []
    for row in rows:  # the scales hold from the bottom up until the first that does not
        if row["max_timing_error"] > TOLERANCE:
            break
        holding.append(row["time_scale"])
    report = {
        "benchmark": "emulator",
        "units": UNITS,
        "tolerance": TOLERANCE,
        "sustained_time_scale": max(holding) if holding else None,
        "scales": rows,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "note": "medians over repeats; CPU share of the emulator process (1.0 = one core)",
    }
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {OUTPUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
