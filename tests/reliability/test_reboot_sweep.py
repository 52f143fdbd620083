"""A unit that reboots by itself, the reboot landing in every phase of the power-on sequence
and of re-establishing the unit after an earlier reboot (ICD A.5).

The emulator starts unpowered, so boot 1 is the power-up through the table's coil (the bench
sends no RESET to a unit it has just powered); later boots are reboots the profile injects,
and the bench's RESET when a reboot cut its power-on short. The truth is the unit's own
traffic in the capture: its HELLOs say which boots the bench saw, its MEASURE commands and
RESULT events say which measurements were made, and the plan how many must be in the report.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from protocol.messages import Hello, MsgId, NakCode, ResultEvent, decode_message
from tests.reliability.bench_setup import (
    FIXTURES,
    LIMITS,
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

QUICK = tomllib.loads((FIXTURES / "plans" / "quick.toml").read_text(encoding="utf-8"))
# The first reboot of the runs that have two: right after the unit accepted the second
# orientation's MEASURE (boot 1's first MEASURE is the first orientation's).
MID_RUN = {"boot": 1, "after_command": "MEASURE", "nth": 2}
# The good unit's A.5 timings (fixtures/units/good.toml): HELLO at 0.2 s, SPIN_UP at 10 s,
# READY and the automatic measurement at 60 s, its RESULT at 166.5 s.
BEFORE_HELLO_S, SPIN_UP_S, READY_S, AUTOMATIC_S = 0.1, 30.0, 60.0, 100.0

SWEEP = {
    # During the power-on: the bench waits for the power-up's HELLO (a reboot it cannot
    # see: the next boot's HELLO is the one it waits for), or for the power-up's boot to
    # spin up, turn READY and measure by itself.
    "power-up-before-hello": [{"boot": 1, "at_uptime_s": BEFORE_HELLO_S}],
    "power-on-spin-up": [{"boot": 1, "at_uptime_s": SPIN_UP_S}],
    "power-on-ready": [{"boot": 1, "at_uptime_s": READY_S}],
    "power-on-automatic": [{"boot": 1, "at_uptime_s": AUTOMATIC_S}],
    # One reboot mid-run, landing in an orientation's GET_RAW or GET_SAMPLES.
    "mid-run-get-raw": [{"boot": 1, "after_command": "GET_RAW", "nth": 2}],
    "mid-run-get-samples": [{"boot": 1, "after_command": "GET_SAMPLES", "nth": 3}],
    # A reboot mid-run, then another in each phase of re-establishing the unit after it.
    "again-before-hello": [MID_RUN, {"boot": 2, "at_uptime_s": BEFORE_HELLO_S}],
    "again-spin-up": [MID_RUN, {"boot": 2, "at_uptime_s": SPIN_UP_S}],
    "again-ready": [MID_RUN, {"boot": 2, "at_uptime_s": READY_S}],
    "again-automatic": [MID_RUN, {"boot": 2, "at_uptime_s": AUTOMATIC_S}],
    "again-get-raw": [MID_RUN, {"boot": 2, "after_command": "GET_RAW"}],
    "again-get-samples": [MID_RUN, {"boot": 2, "after_command": "GET_SAMPLES"}],
}


def run_with_reboots(
    tmp_path: Path, reboots: list[dict[str, Any]], after_reboot: str = "wait"
) -> tuple[dict[str, Any], Path, int]:
    """The quick plan's steps and orientations (with limits a good unit passes) on a unit
    with these reboots; the report, its folder and the boots the unit went through."""
    plan = write_plan(
        tmp_path / "quick.toml",
        QUICK["orientations"],
        sample_s=QUICK["sample_s"],
        steps=QUICK["steps"],
        limits=LIMITS,
        after_reboot=after_reboot,
    )
    profile = write_profile(tmp_path / "unit.toml", faults={"reboots": reboots})
    with emulator([profile], power_on=False) as handle:
        station = write_station(tmp_path / "station.toml", handle.table_url, handle.unit_ports)
        code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--station", str(station)))
        boots = handle.units[0].boots
    report, run_dir = the_report(tmp_path / "out")
    assert report["complete"], stderr
    assert_good_unit_passed(code, report)
    # The emulated unit turns READY and begins its automatic measurement at one instant, so
    # a bench that sends only what the state it last saw allows is never told "not now".
    refusals = [
        decode_message(frame)
        for _, way, frame in decoded_capture(run_dir / "capture-slot0.nbcap")
        if way == "rx" and frame.msg_id == MsgId.NAK
    ]
    assert not [nak for nak in refusals if nak.code in (NakCode.BUSY, NakCode.NOT_READY)]
    return report, run_dir, boots


def assert_every_boot_reported(
    report: dict[str, Any], run_dir: Path, boots: int, resets: int = 0
) -> None:
    """Each boot the unit announced (from the power-up's on) is the report's, in order;
    each but the power-up and those of the bench's `resets` has its reboot event, and every
    run of reboots ends in a recovery."""
    hellos = [
        decode_message(frame).boot_id
        for _, way, frame in decoded_capture(run_dir / "capture-slot0.nbcap")
        if way == "rx" and frame.msg_id == Hello.MSG_ID
    ]
    unit = report["units"][0]
    announced = list(dict.fromkeys(hellos))
    assert unit["boot_ids"] == announced
    assert len(announced) <= boots  # a reboot before its HELLO announces nothing
    reboots = [e["detail"] for e in unit["events"] if e["kind"] == "reboot"]
    assert len(reboots) == len(announced) - 1 - resets
    rebooted = {int(detail.split()[2], 16) for detail in reboots}  # "new BOOT_ID 0x... during"
    assert rebooted <= set(announced[1:])
    kinds = [e["kind"] for e in unit["events"] if e["kind"] in ("reboot", "recovered")]
    assert kinds[-1:] == (["recovered"] if reboots else [])
    assert "recovered, recovered" not in ", ".join(kinds)  # each recovery follows a reboot


def assert_only_interrupted_measurements_repeated(report: dict[str, Any], run_dir: Path) -> int:
    """One record per orientation of the plan, each the unit's own result; every MEASURE
    whose result is not in the report was cut short by a reboot (a HELLO before the next
    MEASURE). Returns how many records are automatic measurements kept in their place."""
    unit = report["units"][0]
    assert sorted(orientation_indices(report)) == list(range(len(QUICK["orientations"])))
    assert {m["measured"]["latitude_deg"] for m in unit["measurements"]} == {STATION_LATITUDE_DEG}
    recorded = {m["result_id"]: m for m in unit["measurements"]}
    assert len(recorded) == len(unit["measurements"])

    frames = decoded_capture(run_dir / "capture-slot0.nbcap")
    results = {
        frame.ref: decode_message(frame)
        for _, way, frame in frames
        if way == "rx" and frame.msg_id == ResultEvent.MSG_ID
    }
    automatic = {
        result.result_id
        for _, way, frame in frames
        if way == "rx" and frame.msg_id == ResultEvent.MSG_ID and frame.ref == 0
        for result in [decode_message(frame)]
    }
    measures = [
        (i, frame.seq)
        for i, (_, way, frame) in enumerate(frames)
        if way == "tx" and frame.msg_id == MsgId.MEASURE
    ]
    for n, (i, seq) in enumerate(measures):
        result = results.get(seq)
        if result is not None and result.result_id in recorded:
            continue
        end = measures[n + 1][0] if n + 1 < len(measures) else len(frames)
        assert any(
            way == "rx" and frame.msg_id == Hello.MSG_ID for _, way, frame in frames[i:end]
        ), f"MEASURE SEQ {seq} was repeated though no reboot interrupted it"
    commanded = {r.result_id for r in results.values()} - automatic
    kept = [m for m in unit["measurements"] if m["result_id"] in automatic]
    assert all("AUTO" in m["measured"]["flags"] and m["attempts"] > 1 for m in kept)
    assert set(recorded) <= commanded | automatic
    return len(kept)


@pytest.mark.parametrize("phase", SWEEP)
def test_a_reboot_in_any_phase_is_recovered_from(tmp_path, phase):
    reboots = SWEEP[phase]
    report, run_dir, boots = run_with_reboots(tmp_path, reboots)
    # The power-up, one boot for each reboot, and the bench's RESET when the power-on was cut
    # short (it starts again; before the HELLO the bench saw nothing).
    again = phase.startswith("power-on")
    assert boots == 1 + len(reboots) + again
    assert_every_boot_reported(report, run_dir, boots, resets=again)
    kept = assert_only_interrupted_measurements_repeated(report, run_dir)
    interrupted = [m for m in report["units"][0]["measurements"] if m["attempts"] > 1]
    assert kept <= len(interrupted) == (0 if phase.startswith("power") else 1)


def test_the_automatic_result_after_a_reboot_stands_for_the_interrupted_measurement(tmp_path):
    report, run_dir, _ = run_with_reboots(tmp_path, [MID_RUN])
    assert assert_only_interrupted_measurements_repeated(report, run_dir) == 1


def test_with_after_reboot_abort_the_automatic_measurement_is_aborted(tmp_path):
    report, run_dir, _ = run_with_reboots(tmp_path, [MID_RUN], after_reboot="abort")
    assert assert_only_interrupted_measurements_repeated(report, run_dir) == 0
    frames = decoded_capture(run_dir / "capture-slot0.nbcap")
    assert any(way == "tx" and frame.msg_id == MsgId.ABORT for _, way, frame in frames)
