"""Time to first north, counted from when the bench powered the unit or reset it.

The emulated unit's A.5 sequence starts at its boot, whether the table's coil switched its
power on or a RESET rebooted it; it sends its automatic RESULT at READY (ready_s) plus one
measurement of its default sample time (two windows, the indexing, the computing). That is
the truth, from the profile alone. The bench counts from the instant it switched the coil
or sent the RESET, which precedes the boot, to the RESULT's arrival, which follows the
sending: never less than the truth, and more only by the host's latencies times the time
scale. Both paths, a station with the power coil and one without, must agree so.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from protocol.messages import MsgId
from tests.reliability.bench_setup import (
    DEFAULT_TABLE_MAP,
    GOOD_PROFILE,
    bench_args,
    decoded_capture,
    emulator,
    run_in_process,
    table_map,
    the_report,
    write_plan,
    write_station,
)

pytestmark = pytest.mark.e2e

TIME_SCALE = 50.0  # low, so that a host's latency is small in instrument time
# What the host may add between the bench's instant and the unit's, and between the unit's
# RESULT and its arrival (serial, event loop and thread scheduling on a loaded CI host).
HOST_MARGIN_WALL_S = 0.1


def truth_s(profile: Path) -> float:
    """ICD A.5 as the profile times it: READY, then one measurement of the default sample."""
    timing = tomllib.loads(profile.read_text())["timing"]
    measurement = 2 * timing["sample_ms"] / 1000 + timing["indexing_s"] + timing["computing_s"]
    return timing["ready_s"] + measurement


def first_north(tmp_path: Path, name: str, *, coil: bool) -> tuple[float, int]:
    """One power-on: the unit's power off and the station's coil switching it (`coil`), or
    the unit on its own supply and a table map without a coil. The time to first north the
    report gives, and the RESET frames the bench sent (from its capture)."""
    folder = tmp_path / name
    folder.mkdir()
    layout = DEFAULT_TABLE_MAP if coil else table_map(folder, "[coils]\ndut_power = 0\n", "")
    plan = write_plan(folder / "plan.toml", (), steps=("power_on",))
    with emulator(
        [GOOD_PROFILE], time_scale=TIME_SCALE, table_map=layout, power_on=not coil
    ) as handle:
        station = write_station(
            folder / "station.toml",
            handle.table_url,
            handle.unit_ports,
            time_scale=TIME_SCALE,
            table_map=layout,
        )
        run_in_process(bench_args(plan, folder / "out", "--station", str(station)))
    report, run_dir = the_report(folder / "out")
    frames = decoded_capture(run_dir / "capture-slot0.nbcap")
    resets = sum(
        direction == "tx" and frame.msg_id == MsgId.RESET for _, direction, frame in frames
    )
    return report["units"][0]["time_to_first_north_s"], resets


def test_both_paths_count_from_the_bench_powering_or_resetting_the_unit(tmp_path: Path) -> None:
    powered, resets_after_power = first_north(tmp_path, "coil", coil=True)
    reset, resets = first_north(tmp_path, "reset", coil=False)
    # The coil's power-up is the boot: no RESET after it; without the coil, one RESET.
    assert (resets_after_power, resets) == (0, 1)
    truth = truth_s(GOOD_PROFILE)  # 60 + 2 x 50 + 6 + 0.5 = 166.5 s
    margin = 2 * HOST_MARGIN_WALL_S * TIME_SCALE
    for value in (powered, reset):
        # Never before the truth (the bench's instant precedes the boot; rounded to 1 ms).
        assert truth - 0.001 <= value <= truth + margin, (powered, reset, truth)
    assert abs(powered - reset) <= margin
    print(f"\ntime to first north: coil {powered} s, RESET {reset} s, truth {truth} s")
