"""A long cable and a loose connector: bit errors on what the unit sends, bytes lost on what
it receives, delays. The truth is the same run on a clean line: the emulator draws each
result's noise from its seed and result id alone, so a bench that loses nothing and repeats
nothing measures exactly the same numbers; the man-in-the-middle counts what it broke, and
the capture, decoded afresh, shows what reached the bench and what the bench sent again.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pytest

from bench.emulator.mitm import LaneCounters, LineFaults, SerialMitm
from protocol.messages import MsgId, decode_message
from tests.reliability.bench_setup import (
    LIMITS,
    STATION_LATITUDE_DEG,
    assert_good_unit_passed,
    bench_args,
    capture_decoders,
    emulator,
    run_in_process,
    the_report,
    write_plan,
    write_profile,
    write_station,
)

pytestmark = pytest.mark.e2e

SEED = 3
FOUR_HEADINGS = [{"azimuth_deg": a} for a in (0, 90, 180, 270)]


def results(report: dict[str, Any]) -> list[tuple[Any, ...]]:
    """What the unit measured, result by result: equal runs measured the same things."""
    return [
        (m["orientation_index"], m["result_id"], m["measured"]["azimuth_deg"])
        for m in report["units"][0]["measurements"]
    ]


def same_until_a_repeat(report: dict[str, Any], clean: dict[str, Any]) -> int:
    """Every result before the first repeated measurement equals the clean run's (a repeat
    draws new result ids, hence new noise); the count of equal results."""
    measurements = report["units"][0]["measurements"]
    equal = 0
    for mine, theirs in zip(results(report), results(clean), strict=True):
        if measurements[equal]["attempts"] > 1:
            break
        assert mine == theirs
        equal += 1
    return equal


def failures(decoder: Mapping[str, int]) -> int:
    return decoder["header_crc_errors"] + decoder["payload_crc_errors"] + decoder["invalid_headers"]


def decoder_failures(report: dict[str, Any]) -> int:
    return failures(report["units"][0]["link"]["decoder"])


def line_as_captured(run_dir: Path) -> tuple[int, int]:
    """What the capture's raw bytes show, decoded afresh: the unit's frames that fail their
    checks, and the commands the bench sent again (A.2: the identical frame, same SEQ)."""
    frames, decoders = capture_decoders(run_dir / "capture-slot0.nbcap")
    sent = [frame for _, direction, frame in frames if direction == "tx"]
    again = sum(frame in sent[:i] for i, frame in enumerate(sent))
    return failures(asdict(decoders["rx"].counters)), again


def run_bench(
    tmp_path: Path,
    plan: Path,
    profile: Path,
    to_bench: LineFaults | None = None,
    to_unit: LineFaults | None = None,
) -> tuple[int, dict[str, Any], Path, dict[str, LaneCounters]]:
    """The bench on an emulated unit that boots when the bench powers it (so result ids do
    not depend on how long the start took), through the man-in-the-middle if faults are
    given. The exit code, the report, its folder and the MITM's counters."""
    with contextlib.ExitStack() as stack:
        handle = stack.enter_context(emulator([profile], seed=SEED, power_on=False))
        port = handle.units[0].port
        mitm = None
        if to_bench is not None or to_unit is not None:
            mitm = stack.enter_context(
                SerialMitm(
                    port,
                    tmp_path / "nf0",
                    to_bench=to_bench or LineFaults(),
                    to_unit=to_unit or LineFaults(),
                )
            )
            port = str(mitm.path)
        station = write_station(tmp_path / "station.toml", handle.table_url, [port])
        code, stderr = run_in_process(bench_args(plan, tmp_path / "out", "--station", str(station)))
        counters = {} if mitm is None else {d: mitm.counters(d) for d in ("to_bench", "to_unit")}
    report, run_dir = the_report(tmp_path / "out")
    assert report["complete"], stderr
    return code, report, run_dir, counters


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("plan")
    steps = ["power_on", "self_test", "orientations"]
    return write_plan(folder / "noisy.toml", FOUR_HEADINGS, steps=steps)


@pytest.fixture(scope="module")
def clean(plan: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The reference: the same unit, seed and plan on a perfect line."""
    folder = tmp_path_factory.mktemp("clean")
    code, report, run_dir, _ = run_bench(folder, plan, write_profile(folder / "clean.toml"))
    assert_good_unit_passed(code, report)
    # Nothing fails to decode; whatever is sent again is counted.
    assert line_as_captured(run_dir) == (0, report["units"][0]["link"]["retransmissions"])
    # The bench powered the unit: it spoke only after the unit's HELLO. A command sent while
    # the unit boots is lost, and the wait for its retry lets the power-up boot start its
    # automatic measurement, which takes a result id and shifts every later result's noise.
    frames, _ = capture_decoders(run_dir / "capture-slot0.nbcap")
    first_hello = next(t for t, d, frame in frames if d == "rx" and frame.msg_id == MsgId.HELLO)
    first_command = next(t for t, d, _ in frames if d == "tx")
    assert first_command > first_hello
    return report


def test_a_noisy_line_at_the_specified_rates_changes_no_result(plan, clean, tmp_path):
    """Bit error rate 1e-4 on the unit's output, 1e-3 byte loss on its input (the profile's
    own line faults): the clean run's results, checks and verdict, and counters that show
    what the line did."""
    profile = write_profile(
        tmp_path / "noisy.toml", faults={"tx_bit_error_rate": 1e-4, "rx_drop_rate": 1e-3}
    )
    code, report, run_dir, _ = run_bench(tmp_path, plan, profile)
    assert same_until_a_repeat(report, clean) >= 1
    unit, reference = report["units"][0], clean["units"][0]
    assert_good_unit_passed(code, report)
    outcomes = [(c["name"], c["outcome"]) for c in unit["checks"]]
    assert outcomes == [(c["name"], c["outcome"]) for c in reference["checks"]]
    assert all(m["measured"]["latitude_deg"] == STATION_LATITUDE_DEG for m in unit["measurements"])
    # The line was hit in every run: the unit's bit errors, drawn from SEED byte by byte, fall
    # within the first half of the 6 kB it sends, so frames fail their CRCs, replies among them.
    failed, sent_again = line_as_captured(run_dir)
    assert failed > 0 and sent_again > reference["link"]["retransmissions"]
    assert decoder_failures(report) == failed
    assert unit["link"]["retransmissions"] == sent_again


def test_the_counters_show_every_error_the_line_made(plan, clean, tmp_path):
    """Rates at which both directions are hit in every run: the MITM draws its faults byte by
    byte from its seed, and with seed 0 it drops the bench's 117th and 552nd bytes and
    corrupts the unit's from the 223rd on, well within what every run sends."""
    code, report, run_dir, mitm = run_bench(
        tmp_path,
        plan,
        write_profile(tmp_path / "unit.toml"),
        LineFaults(bit_error_rate=2e-4),
        LineFaults(drop_rate=5e-3),
    )
    same_until_a_repeat(report, clean)
    assert_good_unit_passed(code, report)
    corrupted, dropped = mitm["to_bench"].bytes_corrupted, mitm["to_unit"].bytes_dropped
    assert corrupted > 0 and dropped > 0
    link = report["units"][0]["link"]
    # Every byte on this line belongs to a frame: a corrupted one fails that frame's checks.
    failed, sent_again = line_as_captured(run_dir)
    assert decoder_failures(report) == failed > 0
    # A command that lost a byte is never answered: the bench had to send it again.
    assert link["retransmissions"] == sent_again > clean["units"][0]["link"]["retransmissions"]


def test_a_long_slow_cable_is_waited_for(tmp_path):
    """0.25..0.35 s each way (at this time scale, minutes of instrument time): round trips
    longer than one attempt's wait, so the unit's replays (A.2) and the late originals both
    arrive; one is taken, the other matches nothing (as does RESET's late reply, which the
    bench stops waiting for: the HELLO is its answer).

    The truth is the unit's own RESULTs as they reached the bench, not the clean run's.
    """
    steps = ["power_on", "orientations"]
    # Two orientations (one cannot prove a mean: it shows no spread). The RMS's 90 % upper
    # bound is then 3.1 times the RMS and the mean's |mean| + 2.2 s, so the RMS and mean
    # limits are 8 times those of the longer plans (a good unit meets them with certainty).
    # The time to first north runs from the coil's switching to the RESULT's arrival, so it
    # carries the RESULT's way through the cable: up to 0.35 s, 350 instrument seconds at
    # this time scale, beside the unit's 166.5 s.
    limits = {
        **LIMITS,
        "azimuth_rms_deg": 8 * LIMITS["azimuth_rms_deg"],
        "azimuth_mean_deg": 8 * LIMITS["azimuth_mean_deg"],
        "time_to_first_north_s": 600.0,
    }
    two = [{"azimuth_deg": 0}, {"azimuth_deg": 180}]
    plan = write_plan(tmp_path / "two.toml", two, steps=steps, limits=limits)
    late = LineFaults(delay_s=0.25, jitter_s=0.1)
    code, report, run_dir, _ = run_bench(
        tmp_path, plan, write_profile(tmp_path / "unit.toml"), late, late
    )
    frames, _ = capture_decoders(run_dir / "capture-slot0.nbcap")
    results_ids = (MsgId.RESULT, MsgId.GET_RESULT)  # the event, or the reply that fetched it
    received = [decode_message(f) for _, d, f in frames if d == "rx" and f.msg_id in results_ids]
    unit_sent = {result.result_id: result.azimuth_deg for result in received}
    measured = results(report)
    assert [orientation for orientation, _, _ in measured] == [0, 1]
    assert all(azimuth == unit_sent[result_id] for _, result_id, azimuth in measured)
    assert_good_unit_passed(code, report)
    link = report["units"][0]["link"]
    assert decoder_failures(report) == 0
    assert link["retransmissions"] > 0
    assert 0 < link["unmatched_replies"] <= link["retransmissions"] + 1
