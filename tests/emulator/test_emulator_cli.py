"""`northbench emulate` as a separate process: one JSON line, live endpoints, clean exit."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

from emulator_helpers import TableClient

from protocol.link import Link
from protocol.messages import GetInfo

COMMAND = [sys.executable, "-m", "bench.emulator.cli"]


def test_prints_endpoints_serves_them_and_stops_on_sigterm() -> None:
    args = ["--units", "2", "--time-scale", "1000", "--seed", "5", "--slot-offsets", "0,90"]
    process = subprocess.Popen(
        [*COMMAND, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        line = process.stdout.readline()
        endpoints = json.loads(line)
        assert endpoints["time_scale"] == 1000.0 and endpoints["seed"] == 5
        assert endpoints["table"].startswith("tcp://127.0.0.1:")
        serials = [unit["serial"] for unit in endpoints["units"]]
        assert len(set(serials)) == 2
        for unit in endpoints["units"]:
            with Link(unit["port"]) as link:
                assert link.request(GetInfo()).serial == unit["serial"]
        table = TableClient(endpoints["table"])
        table.power(True)
        table.close()
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
        assert process.stdout.read() == ""  # exactly one line
    finally:
        process.kill()
        process.wait()


def test_bad_profile_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "unit.toml"
    bad.write_text("[sensor]\narw_dpsh = -1.0\n")
    done = subprocess.run(
        [*COMMAND, "--profile", str(bad)], capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "sensor.arw_dpsh" in done.stderr
