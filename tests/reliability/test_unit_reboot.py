"""A unit that reboots by itself mid-run (a brown-out): new BOOT_ID, latitude and results gone.

The truth: the unit's own HELLOs in the capture say which boots there were; its panel dial
reads another latitude than the station's, so a result computed after a reboot without the
latitude sent again shows the dial's value; and the plan says how many measurements to make.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol.messages import Hello, decode_message
from tests.reliability.bench_setup import (
    STATION_LATITUDE_DEG,
    assert_good_unit_passed,
    bench_args,
    decoded_capture,
    emulator,
    orientation_indices,
    run_in_process,
    the_report,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e

SIX_HEADINGS = [{"azimuth_deg": a} for a in (0, 60, 120, 180, 240, 300)]


def commands_in_one_boot(tmp_path: Path, plan: Path) -> int:
    """The commands a unit that never reboots receives in a run of `plan` after its boot (the
    power-up through the coil, which the bench does not follow with a RESET): in the capture,
    from its last HELLO to the end."""
    out = tmp_path / "steady"
    with emulator([write_profile(tmp_path / "steady.toml")], power_on=False) as handle:
        station = write_station(
            tmp_path / "steady-station.toml", handle.table_url, handle.unit_ports
        )
        code, _ = run_in_process(bench_args(plan, out, "--station", str(station)))
    report, run_dir = the_report(out)
    assert_good_unit_passed(code, report)
    frames = decoded_capture(run_dir / "capture-slot0.nbcap")
    hellos = [
        i
        for i, (_, way, frame) in enumerate(frames)
        if way == "rx" and frame.msg_id == Hello.MSG_ID
    ]
    return sum(way == "tx" and frame.is_command for _, way, frame in frames[hellos[-1] :])


def test_a_reboot_mid_run_is_noticed_recovered_from_and_reported(tmp_path):
    plan = write_plan(tmp_path / "six.toml", SIX_HEADINGS)
    whole_run = commands_in_one_boot(tmp_path, plan)
    # The unit reboots about every half run: in the middle of the run, and each boot still
    # leaves room for a recovery and a whole measurement (each about a sixth of the run).
    reboot_after = whole_run // 2
    assert 2 * whole_run / len(SIX_HEADINGS) < reboot_after < whole_run
    profile = write_profile(
        tmp_path / "brown-out.toml", faults={"reboot_after_commands": reboot_after}
    )
    with emulator([profile], power_on=False) as handle:
        station = write_station(tmp_path / "station.toml", handle.table_url, [handle.unit_ports[0]])
        code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--station", str(station)))
        boots = handle.units[0].boots
        last_boot_id = handle.units[0].boot_id
    report, run_dir = the_report(tmp_path / "out")
    assert report["complete"], stderr
    print(f"\n{whole_run} commands in a whole run; rebooting after {reboot_after}: {boots} boots")
    assert_good_unit_passed(code, report)
    unit = report["units"][0]

    # Every orientation measured exactly once; the interrupted one was repeated.
    assert sorted(orientation_indices(report)) == list(range(len(SIX_HEADINGS)))
    assert any(m["attempts"] > 1 for m in unit["measurements"])
    # The latitude was sent again after the reboot: no result used the dial's.
    assert {m["measured"]["latitude_deg"] for m in unit["measurements"]} == {STATION_LATITUDE_DEG}

    # Each boot the unit announced is in the report, in order: the power-up (the bench
    # powered the unit, so it sends no RESET), then each reboot.
    hellos = [
        decode_message(frame).boot_id
        for _, direction, frame in decoded_capture(run_dir / "capture-slot0.nbcap")
        if direction == "rx" and frame.msg_id == Hello.MSG_ID
    ]
    assert unit["boot_ids"] == list(dict.fromkeys(hellos))
    assert len(unit["boot_ids"]) == boots >= 2
    assert unit["boot_ids"][-1] == last_boot_id
    reboots = [e for e in unit["events"] if e["kind"] == "reboot"]
    for reboot, boot_id in zip(reboots, unit["boot_ids"][1:], strict=True):
        assert f"{boot_id:#010x}" in reboot["detail"]
    assert all(e["recovery_wall_s"] >= 0 for e in unit["events"] if e["kind"] == "recovered")
