"""An operator's Ctrl-C, or a supervisor's SIGTERM, at a moment the run does not choose; then
`northbench run --resume RUN_DIR`, which completes the run into the same report.

`northbench run` runs as a child process, signalled as an operator would. With an emulator
in this process the test reads the table directly: stopped means not moving, short of the
target it was moving to.
"""

from __future__ import annotations

import signal
import sqlite3
import time
from pathlib import Path
from typing import Any

import pytest

from bench.config.table_map import Mode, StatusBit
from tests.reliability.bench_setup import (
    FAST,
    assert_good_unit_passed,
    bench_args,
    emulator,
    journal_entries,
    journaled_measurements,
    one_line,
    orientation_indices,
    run_child,
    signal_child,
    staging_dir,
    start_child,
    table_map,
    the_report,
    wait_for,
    wait_for_measurements,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e

FOUR_HEADINGS = [{"azimuth_deg": a} for a in (0, 90, 180, 270)]


def assert_partial(stderr: str, out: Path, signame: str) -> tuple[dict[str, Any], Path]:
    assert one_line(stderr) == f"northbench run: interrupted by {signame}"
    report, run_dir = the_report(out)
    assert not report["complete"] and report["verdict"] == "error"
    assert report["timeline"][-1]["what"] == "table stopped"
    measured = report["units"][0]["measurements"]
    assert 1 <= len(measured) < len(FOUR_HEADINGS)
    assert measured == journaled_measurements(run_dir)
    return report, run_dir


def assert_resumed(
    partial: dict[str, Any], run_dir: Path, out: Path, code: int, stderr: str
) -> dict[str, Any]:
    """The resumed run completed the same report without measuring anything twice, and the
    good unit passed it."""
    report, resumed_dir = the_report(out)
    assert resumed_dir == run_dir
    assert report["run_id"] == partial["run_id"] and report["complete"], stderr
    assert_good_unit_passed(code, report)
    assert sorted(orientation_indices(report)) == list(range(len(FOUR_HEADINGS)))
    before = partial["units"][0]["measurements"]
    assert report["units"][0]["measurements"][: len(before)] == before
    with sqlite3.connect(out / "results.sqlite") as db:
        rows = db.execute(
            "SELECT record_index FROM measurements WHERE run_id = ?", (report["run_id"],)
        ).fetchall()
    assert sorted(index for (index,) in rows) == list(range(len(FOUR_HEADINGS)))
    return report


def test_ctrl_c_writes_the_partial_report_and_resume_completes_it(tmp_path):
    """With --emulate: the resumed run starts a new emulator, whose unit boots afresh."""
    plan = write_plan(tmp_path / "plan.toml", FOUR_HEADINGS, sample_s=50)
    out = tmp_path / "out"
    profile = write_profile(tmp_path / "unit.toml")
    args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
    child = start_child(bench_args(plan, out, *args), tmp_path)
    wait_for_measurements(staging_dir(out), 1)
    stderr = signal_child(child, signal.SIGINT)
    assert child.returncode == 3
    partial, run_dir = assert_partial(stderr, out, "SIGINT")

    code, stderr = run_child(
        ["run", "--resume", str(run_dir), "--no-progress", "--rerun", "off"], tmp_path
    )
    report = assert_resumed(partial, run_dir, out, code, stderr)
    resumed = [t["what"] for t in report["timeline"]]
    assert any(what.startswith("unit re-established") for what in resumed)


def test_sigterm_during_a_move_stops_the_table_short_of_its_target_and_resume_completes(
    tmp_path,
):
    """Against an emulator that outlives the bench: the unit is where the bench left it."""
    slow = table_map(tmp_path, "slew_default_dps = 20.0", "slew_default_dps = 2.0")
    plan = write_plan(tmp_path / "plan.toml", FOUR_HEADINGS)
    out = tmp_path / "out"
    with emulator([write_profile(tmp_path / "unit.toml")], table_map=slow) as handle:
        station = write_station(
            tmp_path / "station.toml", handle.table_url, handle.unit_ports, table_map=slow
        )
        child = start_child(bench_args(plan, out, "--station", str(station)), tmp_path)
        wait_for_measurements(staging_dir(out), 1)
        wait_for(lambda: StatusBit.MOVING in handle.table.state().status, poll_s=0.0005)
        stderr = signal_child(child, signal.SIGTERM)
        assert child.returncode == 3
        state = handle.table.state()
        assert StatusBit.MOVING not in state.status and handle.table.mode is Mode.STOP
        # Stopped on the way, not at the target it was moving to (a 90 degree move).
        assert abs(state.attitude.azimuth_deg - handle.table.target("azimuth")) > 1.0
        partial, run_dir = assert_partial(stderr, out, "SIGTERM")

        code, stderr = run_child(
            ["run", "--resume", str(run_dir), "--no-progress", "--rerun", "off"], tmp_path
        )
        assert_resumed(partial, run_dir, out, code, stderr)


def test_two_ctrl_c_during_power_on_still_leave_a_report_and_resume_powers_on(tmp_path):
    """The second Ctrl-C comes while the first one's ending runs: it must not cut it."""
    plan = write_plan(tmp_path / "plan.toml", FOUR_HEADINGS, sample_s=50)
    out = tmp_path / "out"
    profile = write_profile(tmp_path / "unit.toml")
    args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
    child = start_child(bench_args(plan, out, *args), tmp_path)
    wait_for(lambda: any(e["kind"] == "header" for e in journal_entries(staging_dir(out))))
    child.send_signal(signal.SIGINT)
    time.sleep(0.005)
    stderr = signal_child(child, signal.SIGINT)
    assert child.returncode == 3
    assert one_line(stderr) == "northbench run: interrupted by SIGINT"
    partial, run_dir = the_report(out)
    assert not partial["complete"] and partial["units"][0]["measurements"] == []

    resume = ["run", "--resume", str(run_dir), "--no-progress", "--rerun", "off"]
    code, stderr = run_child(resume, tmp_path)
    assert_resumed(partial, run_dir, out, code, stderr)
    report, _ = the_report(out)
    assert report["units"][0]["time_to_first_north_s"] is not None


def test_a_resumed_sequential_run_walks_its_decision_path_from_the_journal(tmp_path):
    """Interrupted in its first block, resumed: the looks are recomputed from the journalled
    measurements and the run still stops where its path decides, short of the truncation."""
    headings = [{"azimuth_deg": a} for a in range(0, 360, 30)]  # three blocks of four
    plan = write_plan(
        tmp_path / "plan.toml",
        headings,
        sample_s=50,
        decision={"sequential": True, "block_size": 4, "min_orientations": 4},
    )
    out = tmp_path / "out"
    profile = write_profile(tmp_path / "unit.toml")
    args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
    child = start_child(bench_args(plan, out, *args), tmp_path)
    wait_for_measurements(staging_dir(out), 2)
    signal_child(child, signal.SIGINT)
    partial, run_dir = the_report(out)
    assert not partial["complete"]
    code, stderr = run_child(
        ["run", "--resume", str(run_dir), "--no-progress", "--rerun", "off"], tmp_path
    )
    report, _ = the_report(out)
    assert report["complete"], stderr
    assert_good_unit_passed(code, report)
    unit = report["units"][0]
    decision = unit["decision"]
    looks = decision["path"]
    # Within LIMITS the pass line at 4 orientations is below zero: the first pass is at 8.
    assert [look["orientations"] for look in looks] == [4, 8]
    assert decision["stopped"] == {"after": 8, "reason": "rms_good", "decision": "pass"}
    results = [m for m in unit["measurements"] if m["step"] == "orientation"]
    assert len(results) == 8  # the third block was never measured
    assert sum(m["error"]["azimuth_deg"] ** 2 for m in results) == pytest.approx(
        looks[-1]["sum_sq_deg2"]
    )
