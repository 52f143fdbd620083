"""A USB adapter pulled out mid-run, and plugged back in (or not).

The man-in-the-middle closes the bench's pty (the bench's port dies) and removes the path,
then puts a new pty behind the same path. The capture's clock is the host's monotonic clock,
the same in this process: it tells when the bench really talked to the unit again.
"""

from __future__ import annotations

import time

import pytest

from bench.emulator.mitm import LineFaults, SerialMitm
from protocol.capture import read_capture
from tests.reliability.bench_setup import (
    HEADINGS,
    STATION_LATITUDE_DEG,
    Background,
    assert_good_unit_passed,
    bench_args,
    decoded_capture,
    emulator,
    journaled_measurements,
    one_line,
    orientation_indices,
    run_in_process,
    run_with_unplug,
    staging_dir,
    the_report,
    unit_event,
    wait_for_measurements,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e

UNPLUGGED_S = 1.0
SILENT_S = 2.5  # more than MEASURE's three attempts of about 0.6 s each
RECONNECT_WINDOW_S = 4.0


def test_an_adapter_back_within_the_window_costs_one_repeated_measurement(tmp_path):
    code, stderr, unplugged, replugged = run_with_unplug(
        tmp_path, UNPLUGGED_S, window_s=RECONNECT_WINDOW_S
    )
    assert replugged is not None
    report, run_dir = the_report(tmp_path / "out")
    assert report["complete"], stderr
    assert_good_unit_passed(code, report)
    unit = report["units"][0]
    assert sorted(orientation_indices(report)) == list(range(len(HEADINGS)))
    assert {m["measured"]["latitude_deg"] for m in unit["measurements"]} == {STATION_LATITUDE_DEG}
    # Re-identified: the serial is the unit's, and the report says what happened.
    link = unit_event(report, "link")
    recovered = unit_event(report, "recovered")
    assert 0 <= link["downtime_wall_s"] <= UNPLUGGED_S + 0.5
    assert link["downtime_wall_s"] <= recovered["recovery_wall_s"] < RECONNECT_WINDOW_S
    # Nothing crossed while unplugged; the first reply after the replug came promptly.
    frames = decoded_capture(run_dir / "capture-slot0.nbcap")
    received = [t for t, direction, _ in frames if direction == "rx"]
    assert not [t for t in received if unplugged + 0.01 < t < replugged]
    back = min(t for t in received if t >= replugged) - replugged
    # The counters of the dead link are kept: the capture holds every byte of both links.
    captured = sum(
        len(r.data)
        for r in read_capture(run_dir / "capture-slot0.nbcap").records
        if r.direction == "rx"
    )
    assert unit["link"]["bytes_rx"] == captured
    print(
        f"\nreconnect: port back {back:.3f} s after the replug, unit recovered "
        f"{recovered['recovery_wall_s']:.3f} s after the loss was noticed"
    )
    assert back < 1.0


def test_an_adapter_that_stays_away_ends_the_run_with_exit_3_and_keeps_the_results(tmp_path):
    code, stderr, _, _ = run_with_unplug(tmp_path, None, window_s=1.5)
    assert code == 3
    line = one_line(stderr)
    assert str(tmp_path / "ttyUSB0") in line
    assert "not back within 1.5 s" in line
    report, run_dir = the_report(tmp_path / "out")
    assert not report["complete"] and report["verdict"] == "error"
    assert report["error"] in line
    kept = journaled_measurements(run_dir)
    assert len(kept) >= 1
    assert report["units"][0]["measurements"] == kept
    assert report["timeline"][-1]["what"] == "table stopped"


def test_a_loose_connector_silent_for_seconds_costs_one_repeated_measurement(tmp_path):
    """The port stays, the line goes dead both ways (an RS422 connector working loose) for
    longer than MEASURE's three attempts: the bench keeps asking within the reconnect
    window, then repeats the measurement."""
    plan = write_plan(tmp_path / "plan.toml", HEADINGS)
    out = tmp_path / "out"
    dead = LineFaults(drop_rate=1.0)
    # At this time scale seconds of silence are the unit's 30 idle minutes (A.5): it would
    # power itself off, as a real one would after half an hour without a word.
    patient = write_profile(tmp_path / "unit.toml", timing={"idle_power_off_s": 1e6})
    with (
        emulator([patient], power_on=False) as handle,
        SerialMitm(handle.unit_ports[0], tmp_path / "ttyUSB0") as mitm,
    ):

        def loosen() -> None:
            wait_for_measurements(staging_dir(out), 1)
            mitm.set_faults(to_bench=dead, to_unit=dead)
            time.sleep(SILENT_S)
            mitm.set_faults(to_bench=LineFaults(), to_unit=LineFaults())

        station = write_station(tmp_path / "station.toml", handle.table_url, [str(mitm.path)])
        helper = Background(loosen)
        args = ("--station", str(station), "--reconnect-s", str(RECONNECT_WINDOW_S))
        code, stderr = run_in_process(bench_args(plan, out, *args))
        helper.join()
        dropped_to_unit = mitm.counters("to_unit").bytes_dropped
    report, _ = the_report(out)
    assert report["complete"], stderr
    assert_good_unit_passed(code, report)
    assert sorted(orientation_indices(report)) == list(range(len(HEADINGS)))
    unit = report["units"][0]
    assert {m["measured"]["latitude_deg"] for m in unit["measurements"]} == {STATION_LATITUDE_DEG}
    link = unit_event(report, "link")
    assert "no reply" in link["detail"] and 0 < link["downtime_wall_s"] < SILENT_S
    assert any(m["attempts"] == 2 for m in unit["measurements"])
    # The line swallowed commands (the MITM's count): unanswered, timed out and sent again.
    assert dropped_to_unit > 0
    assert unit["link"]["timeouts"] > 0 and unit["link"]["retransmissions"] > 0
