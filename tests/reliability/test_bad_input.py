"""Mistyped files, wrong options, a missing, busy or garbled port, an unreachable table.

Each is said in exactly one line naming the file, key, value or port, with exit code 2 (bad
input) or 3 (could not run) and no traceback. A few run as child processes, to see exactly
what an operator sees on stderr.
"""

from __future__ import annotations

import fcntl
import os
import socket
from pathlib import Path

import pytest

from bench.emulator.mitm import LineFaults, SerialMitm
from tests.reliability.bench_setup import (
    bench_args,
    emulator,
    one_line,
    run_child,
    run_in_process,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e

GOOD_PLAN_LINES = [
    'schema = "northbench.plan/1"',
    'name = "typo"',
    'description = "a plan with one mistake"',
    "sample_s = 20",
    'steps = ["power_on", "orientations"]',
    "orientations = [{ azimuth_deg = 0 }]",
]


def plan_with(tmp_path: Path, replace: str | None, by: str) -> Path:
    """The good plan with the line starting `replace` replaced by `by` (None: appended)."""
    lines = [by if replace and line.startswith(replace) else line for line in GOOD_PLAN_LINES]
    if replace is None:
        lines.append(by)
    path = tmp_path / "typo.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("replace", "by", "said"),
    [
        ("sample_s", "sample_s = 20 s", ["typo.toml", "line 4"]),
        (None, "sample_seconds = 20", ["typo.toml", "sample_seconds"]),
        ("sample_s", 'sample_s = "fast"', ["typo.toml", "sample_s", "'fast'"]),
        ("sample_s", "sample_s = 0.5", ["typo.toml", "sample_s", "0.5"]),
        (
            "orientations",
            "orientations = [{ azimuth_deg = 0, pitch_deg = 45 }]",
            ["pitch_deg", "45"],
        ),
        ("steps", 'steps = ["power_on", "spin"]', ["steps", "'spin'"]),
    ],
    ids=["malformed", "unknown-key", "wrong-type", "out-of-range", "out-of-travel", "bad-step"],
)
def test_a_bad_plan_is_one_line_with_exit_2(tmp_path, replace, by, said):
    plan = plan_with(tmp_path, replace, by)
    code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--emulate"))
    assert code == 2
    line = one_line(stderr)
    for word in said:
        assert word in line
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("*/*/report.json"))


def test_a_bad_station_is_one_line_with_exit_2(tmp_path):
    station = write_station(tmp_path / "station.toml", "tcp://127.0.0.1:502", ["/dev/ttyUSB0"])
    station.write_text(station.read_text().replace("latitude_deg = ", "latitude_deg = 1"))
    plan = write_plan(tmp_path / "plan.toml")
    code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--station", str(station)))
    assert code == 2
    line = one_line(stderr)
    assert "station.toml" in line and "latitude_deg" in line and "131.2" in line


@pytest.mark.parametrize(
    ("option", "said"),
    [
        (["--reconnect-s", "-1"], "--reconnect-s"),
        (["--time-scale", "zero"], "--time-scale"),
        (["--units", "0"], "--units"),
    ],
)
def test_a_bad_option_is_one_line_with_exit_2(tmp_path, option, said):
    plan = write_plan(tmp_path / "plan.toml")
    code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--emulate", *option))
    assert code == 2
    assert said in one_line(stderr)


def closed_tcp_port() -> int:
    """A port on 127.0.0.1 that nobody listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_a_child_process_shows_one_line_for_a_malformed_plan(tmp_path):
    plan = plan_with(tmp_path, "sample_s", "sample_s = = 20")
    code, stderr = run_child(bench_args(plan, tmp_path / "out", "--emulate"), tmp_path)
    assert code == 2
    assert "typo.toml" in one_line(stderr)


def test_an_unreachable_table_is_one_line_with_exit_3_naming_its_url(tmp_path):
    url = f"tcp://127.0.0.1:{closed_tcp_port()}"
    station = write_station(tmp_path / "station.toml", url, ["/dev/null"])
    plan = write_plan(tmp_path / "plan.toml")
    code, stderr = run_child(
        bench_args(plan, tmp_path / "out", "--station", str(station)), tmp_path
    )
    assert code == 3
    assert url in one_line(stderr)


def test_a_missing_serial_port_is_one_line_with_exit_3_naming_it(tmp_path):
    missing = str(tmp_path / "ttyUSB9")
    with emulator([write_profile(tmp_path / "unit.toml")]) as handle:
        station = write_station(tmp_path / "station.toml", handle.table_url, [missing])
        plan = write_plan(tmp_path / "plan.toml")
        code, stderr = run_child(
            bench_args(plan, tmp_path / "out", "--station", str(station)), tmp_path
        )
    assert code == 3
    line = one_line(stderr)
    assert missing in line and "No such file" in line


def test_a_port_another_program_holds_is_busy_exit_3(tmp_path):
    """Busy is an exclusive lock, as pyserial's `exclusive=True` takes it (ptys can be opened
    twice; a second bench on one port would take the other's replies)."""
    with emulator([write_profile(tmp_path / "unit.toml")]) as handle:
        port = handle.unit_ports[0]
        holder = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            fcntl.flock(holder, fcntl.LOCK_EX | fcntl.LOCK_NB)
            station = write_station(tmp_path / "station.toml", handle.table_url, [port])
            plan = write_plan(tmp_path / "plan.toml")
            code, stderr = run_in_process(
                bench_args(plan, tmp_path / "out", "--station", str(station))
            )
        finally:
            os.close(holder)
    assert code == 3
    line = one_line(stderr)
    assert port in line and "busy" in line


def test_a_wrong_baud_rate_is_named_as_the_likely_cause(tmp_path):
    """At a wrong baud rate every byte arrives garbled: bytes, but never a frame."""
    with (
        emulator([write_profile(tmp_path / "unit.toml")]) as handle,
        SerialMitm(
            handle.unit_ports[0], tmp_path / "tty", to_bench=LineFaults(bit_error_rate=0.5)
        ) as mitm,
    ):
        station = write_station(tmp_path / "station.toml", handle.table_url, [str(mitm.path)])
        plan = write_plan(tmp_path / "plan.toml")
        code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--station", str(station)))
    assert code == 3
    line = one_line(stderr)
    assert f"no valid frame from {mitm.path}" in line and "wrong baud rate" in line
