"""A USB adapter that comes back under another name: the station's `reconnect_port`."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from bench.emulator.mitm import SerialMitm
from tests.reliability.bench_setup import (
    HEADINGS,
    Background,
    assert_good_unit_passed,
    bench_args,
    emulator,
    orientation_indices,
    run_in_process,
    staging_dir,
    the_report,
    wait_for_measurements,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e


def test_an_adapter_back_at_the_configured_other_path_is_found_there(tmp_path: Path) -> None:
    plan = write_plan(tmp_path / "plan.toml", HEADINGS)
    out = tmp_path / "out"
    alternate = tmp_path / "ttyUSB-renamed"
    with (
        emulator([write_profile(tmp_path / "unit.toml")], power_on=False) as handle,
        SerialMitm(handle.unit_ports[0], tmp_path / "ttyUSB0") as mitm,
    ):

        def pull_and_rename() -> None:
            wait_for_measurements(staging_dir(out), 1)
            mitm.unplug()
            time.sleep(0.5)
            mitm.replug()
            # The new pty appears under another name only: the old path stays gone.
            os.symlink(os.readlink(mitm.path), alternate)
            mitm.path.unlink()

        station = write_station(tmp_path / "station.toml", handle.table_url, [str(mitm.path)])
        text = station.read_text()
        station.write_text(text + f'reconnect_port = "{alternate}"\n')
        helper = Background(pull_and_rename)
        code, stderr = run_in_process(bench_args(plan, out, "--station", str(station)))
        helper.join()
    report, _ = the_report(out)
    assert report["complete"], stderr
    assert_good_unit_passed(code, report)
    events = [e["kind"] for e in report["units"][0]["events"]]
    assert "link" in events and "recovered" in events
    assert sorted(orientation_indices(report)) == list(range(len(HEADINGS)))
