"""A unit that powered itself off after its idle time (A.5) before the run began: the bench
finds it silent, cycles its power through the table's coil, and runs."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.reliability.bench_setup import (
    FAST,
    HEADINGS,
    assert_good_unit_passed,
    bench_args,
    emulator,
    run_in_process,
    the_report,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e

# The ICD's 30 minutes: at this time scale 1.8 s of wall time, longer than the link's three
# attempts at a command, so the unit does not switch off again while the bench talks to it.
IDLE_POWER_OFF_S = 1800.0


def test_a_unit_that_switched_itself_off_is_power_cycled_and_measured(tmp_path: Path) -> None:
    plan = write_plan(tmp_path / "plan.toml", HEADINGS[:2])
    profile = write_profile(tmp_path / "unit.toml")
    with emulator([profile]) as handle:
        unit = handle.units[0]
        # Boot (60 s), the automatic measurement (about 107 s), then the idle time: it is off.
        deadline = time.monotonic() + (60 + 110 + IDLE_POWER_OFF_S) * 2 / FAST + 2.0
        while handle.call(lambda: unit._alive) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not handle.call(lambda: unit._alive), "the emulated unit did not power itself off"
        station = write_station(tmp_path / "station.toml", handle.table_url, handle.unit_ports)
        code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--station", str(station)))
    report, _ = the_report(tmp_path / "out")
    assert_good_unit_passed(code, report)
    assert any("power cycled" in entry["what"] for entry in report["timeline"]), stderr
