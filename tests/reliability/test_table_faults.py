"""The rate table fails mid-run: emergency stop during a move, a target out of its travel, a
Modbus request that times out or gets an exception reply. Each time the table is told to
stop, the run ends with verdict error and exit code 3, and every measurement made is kept.

The emulated table is the truth for "stopped": its mode and motion are read directly.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from bench.config.table_map import Mode, StatusBit
from bench.emulator.runner import EmulatorHandle
from tests.reliability.bench_setup import (
    DEFAULT_TABLE_MAP,
    HEADINGS,
    Background,
    bench_args,
    emulator,
    journaled_measurements,
    one_line,
    run_in_process,
    staging_dir,
    table_map,
    the_report,
    wait_for,
    wait_for_measurements,
    write_plan,
    write_profile,
    write_station,
)
from tests.reliability.modbus_proxy import ModbusFaultProxy

pytestmark = pytest.mark.e2e


def run_until_fault(
    tmp_path: Path,
    inject: Callable[[EmulatorHandle, ModbusFaultProxy], None],
    *,
    plan: Path | None = None,
    layout: Path = DEFAULT_TABLE_MAP,
) -> tuple[int, str, EmulatorHandle]:
    """Run through a Modbus proxy against an emulated table laid out as `layout`; `inject`
    runs beside the bench after the first measurement is journaled. Returns exit code, stderr
    and the (stopped) emulator for its table."""
    plan = plan or write_plan(tmp_path / "plan.toml", HEADINGS)
    out = tmp_path / "out"
    with emulator([write_profile(tmp_path / "unit.toml")], table_map=layout) as handle:
        host, port = handle.table_url.removeprefix("tcp://").split(":")
        proxy = ModbusFaultProxy(host, int(port))
        try:
            # The bench reads the shipped map; `layout` is the table as it really is.
            station = write_station(
                tmp_path / "station.toml", proxy.url, handle.unit_ports, table_map=DEFAULT_TABLE_MAP
            )

            def after_first_measurement() -> None:
                wait_for_measurements(staging_dir(out), 1)
                inject(handle, proxy)

            helper = Background(after_first_measurement)
            code, stderr = run_in_process(bench_args(plan, out, "--station", str(station)))
            helper.join()
        finally:
            proxy.close()
    return code, stderr, handle


def assert_ended_with_results_kept(tmp_path: Path, code: int, stderr: str) -> dict[str, Any]:
    assert code == 3
    line = one_line(stderr)
    report, run_dir = the_report(tmp_path / "out")
    assert report["verdict"] == "error" and not report["complete"]
    assert report["error"] in line
    kept = journaled_measurements(run_dir)
    assert len(kept) >= 1
    assert report["units"][0]["measurements"] == kept
    assert report["timeline"][-1]["what"] == "table stopped"
    return report


def assert_table_stopped(handle: EmulatorHandle) -> None:
    state = handle.table.state()
    assert StatusBit.MOVING not in state.status
    assert handle.table.mode is Mode.STOP


def test_an_emergency_stop_during_a_move_ends_the_run_and_keeps_the_results(tmp_path):
    # A slow table, so that the move to the second heading lasts a minute of instrument time.
    layout = table_map(tmp_path, "slew_default_dps = 20.0", "slew_default_dps = 2.0")

    def press_the_button(handle: EmulatorHandle, proxy: ModbusFaultProxy) -> None:
        wait_for(lambda: StatusBit.MOVING in handle.table.state().status, poll_s=0.0005)
        handle.call(handle.table.inject_estop)

    code, stderr, handle = run_until_fault(tmp_path, press_the_button, layout=layout)
    report = assert_ended_with_results_kept(tmp_path, code, stderr)
    assert "emergency stop" in report["error"]
    assert_table_stopped(handle)


def test_a_target_out_of_the_tables_travel_faults_the_table_and_ends_the_run(tmp_path):
    # This table tilts 3 degrees at most, though its map file says 30 (so the bench's check
    # of the plan against the map passes); the plan's third orientation wants 5.
    pitch = "[axes.pitch]\nmin_deg = {0}\nmax_deg = {1}"
    layout = table_map(tmp_path, pitch.format(-30.0, 30.0), pitch.format(-3.0, 3.0))
    orientations = [*HEADINGS[:2], {"azimuth_deg": 240, "pitch_deg": 5}]
    plan = write_plan(tmp_path / "tilt.toml", orientations)
    code, stderr, handle = run_until_fault(tmp_path, lambda h, p: None, plan=plan, layout=layout)
    report = assert_ended_with_results_kept(tmp_path, code, stderr)
    assert "travel limit" in report["error"]
    assert len(report["units"][0]["measurements"]) == 2
    assert_table_stopped(handle)


@pytest.mark.parametrize(
    ("how", "requests", "said"),
    [
        # pymodbus tries each request twice (retries=1): both swallowed is a timeout.
        ("drop", 2, "No response received"),
        ("exception", 1, "Modbus exception 4"),
    ],
)
def test_a_modbus_request_that_fails_ends_the_run_and_the_table_is_still_stopped(
    tmp_path, how, requests, said
):
    code, stderr, handle = run_until_fault(tmp_path, lambda h, p: p.fail_next(requests, how))
    report = assert_ended_with_results_kept(tmp_path, code, stderr)
    assert said in report["error"]
    assert_table_stopped(handle)
