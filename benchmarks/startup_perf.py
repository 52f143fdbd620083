"""Start-up time of the `northbench` command, as a user meets it.

`run`: from the process's start to the first byte the unit receives. `northbench emulate`
serves the unit and the table in a process of its own (time scale 100, as the emulator
station); `northbench run` (the shipped acceptance plan, default options: a Rerun file, the
progress bar) is pointed at a pty this benchmark owns, which relays every byte both ways
between the bench and the emulated unit and timestamps the first byte from the bench. The
run is interrupted after that byte; each repeat gets a fresh emulator, so every run meets a
unit that has just powered on. `--help`, `decode FILE` (the capture of one of those runs)
and `results` (their database) are timed from start to exit. Last, the import time of the
chi-square quantile's library in a fresh interpreter with numpy loaded: scipy.special (what
the verdict uses) against scipy.stats (what it used).

Writes reports/perf/startup.json: per command the median of the repeats (default 5) and
each repeat, against the goals (first byte within 0.7 s, the others under 0.5 s), and the
machine's load average before and after (the machine is shared: a busy one is slower).

Run: .venv/bin/python benchmarks/startup_perf.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "reports" / "perf" / "startup.json"
STATION = ROOT / "fixtures" / "stations" / "emulator.toml"
FIRST_BYTE_GOAL_S = 0.7
QUICK_GOAL_S = 0.5
WAIT_S = 30.0


def northbench() -> list[str]:
    """The console script beside this interpreter (what a user runs), else the module."""
    script = Path(sys.executable).with_name("northbench")
    return [str(script)] if script.exists() else [sys.executable, "-m", "bench.cli"]


class FirstByteRelay:
    """A pty for the bench, relayed to the emulated unit's pty; notes the first byte's time."""

    def __init__(self, unit_port: str):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._unit = os.open(unit_port, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self._unit)
        self.first_byte_at: float | None = None
        self.first_byte = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, name="relay", daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        ends = {self._master: self._unit, self._unit: self._master}
        while not self._stop.is_set():
            ready, _, _ = select.select(list(ends), [], [], 0.05)
            for source in ready:
                try:
                    data = os.read(source, 4096)
                except OSError:
                    continue  # the other side is between opens
                if source == self._master and self.first_byte_at is None and data:
                    self.first_byte_at = time.monotonic()
                    self.first_byte.set()
                os.write(ends[source], data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for fd in (self._master, self._slave, self._unit):
            os.close(fd)


def start_emulator(environment: dict[str, str]) -> tuple[subprocess.Popen[str], dict]:
    process = subprocess.Popen(
        [*northbench(), "emulate", "--time-scale", "100"],
        stdout=subprocess.PIPE,
        text=True,
        env=environment,
    )
    assert process.stdout is not None
    return process, json.loads(process.stdout.readline())


def stop(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGINT)
    try:
        process.wait(WAIT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def time_to_first_byte(folder: Path, environment: dict[str, str]) -> float:
    emulator, endpoints = start_emulator(environment)
    relay = FirstByteRelay(endpoints["units"][0]["port"])
    try:
        command = [
            *northbench(),
            "run",
            "--station",
            str(STATION),
            "--instrument",
            relay.path,
            "--table",
            endpoints["table"],
            "--out",
            str(folder / "reports"),
            "--db",
            str(folder / "results.sqlite"),
        ]
        started = time.monotonic()
        run = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=environment
        )
        if not relay.first_byte.wait(WAIT_S):
            raise RuntimeError(f"no byte reached the unit within {WAIT_S} s")
        assert relay.first_byte_at is not None
        elapsed = relay.first_byte_at - started
        stop(run)  # interrupted: exit code 3, the partial report written
        return elapsed
    finally:
        relay.close()
        stop(emulator)


def wall_s(arguments: list[str], environment: dict[str, str]) -> float:
    started = time.monotonic()
    subprocess.run(
        [*northbench(), *arguments],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=environment,
        check=True,
    )
    return time.monotonic() - started


def import_s(module: str) -> float:
    """Seconds `import module` takes in a fresh interpreter that has numpy loaded already."""
    code = (
        "import time, numpy\nstarted = time.perf_counter()\n"
        f"import {module}\nprint(time.perf_counter() - started)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout)


def summary(runs: list[float], goal: float | None = None) -> dict:
    median = statistics.median(runs)
    entry = {"median_s": round(median, 4), "runs_s": [round(r, 4) for r in runs]}
    if goal is not None:
        entry.update(goal_s=goal, met=median <= goal)
    return entry


def run(repeats: int) -> dict:
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        environment = {
            **os.environ,
            "XDG_CONFIG_HOME": str(folder / "config"),
            "XDG_DATA_HOME": str(folder / "data"),
        }
        first_byte = [time_to_first_byte(folder, environment) for _ in range(repeats)]
        capture = next((folder / "reports").glob("**/capture-slot0.nbcap"))
        database = str(folder / "results.sqlite")
        quick = {
            "help": ["--help"],
            "decode": ["decode", str(capture)],
            "results": ["results", "--db", database],
        }
        timed = {
            name: [wall_s(arguments, environment) for _ in range(repeats)]
            for name, arguments in quick.items()
        }
        shutil.rmtree(folder / "reports", ignore_errors=True)
    quantile_imports = {
        module: summary([import_s(module) for _ in range(repeats)])
        for module in ("scipy.special", "scipy.stats")
    }
    return {
        "benchmark": "startup",
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_1min_before": round(load_before[0], 2),
            "load_average_1min_after": round(os.getloadavg()[0], 2),
        },
        "repeats": repeats,
        "run_first_byte": {
            "measured": "process start to the first byte the emulated unit receives",
            **summary(first_byte, FIRST_BYTE_GOAL_S),
        },
        **{f"{name}_wall": summary(runs, QUICK_GOAL_S) for name, runs in timed.items()},
        "chi2_quantile_import_after_numpy": quantile_imports,
    }


def main_benchmark() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    result = run(args.repeats)
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(json.dumps(result, indent=2) + "\n")
    for name, entry in result.items():
        if isinstance(entry, dict) and "median_s" in entry:
            print(f"{name}: median {entry['median_s']:.3f} s (goal {entry['goal_s']} s)")
    for module, entry in result["chi2_quantile_import_after_numpy"].items():
        print(f"import {module}: median {entry['median_s']:.3f} s")


if __name__ == "__main__":
    main_benchmark()
