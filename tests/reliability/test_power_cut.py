"""SIGKILL mid-run (a power cut of the bench's PC): nothing measured may be lost.

The truth is the capture, written by the link's reader as bytes arrive, so it shows what the
unit delivered: each RESULT the bench received before it sent the next MEASURE belongs to a
measurement that was complete (the table moves on only after a result is stored), and must be
in the journal and in the results database. Then --resume finishes the run.
"""

from __future__ import annotations

import signal
import sqlite3

import pytest

from protocol.messages import MsgId, ResultEvent, ResultFlags, decode_message
from tests.reliability.bench_setup import (
    FAST,
    assert_good_unit_passed,
    bench_args,
    decoded_capture,
    journal_entries,
    journaled_measurements,
    one_line,
    orientation_indices,
    run_child,
    signal_child,
    staging_dir,
    start_child,
    the_report,
    wait_for_measurements,
    write_plan,
    write_profile,
)

pytestmark = pytest.mark.e2e

FIVE_HEADINGS = [{"azimuth_deg": a} for a in (0, 72, 144, 216, 288)]


def test_sigkill_loses_no_completed_measurement_and_resume_finishes_the_run(tmp_path):
    plan = write_plan(tmp_path / "plan.toml", FIVE_HEADINGS, sample_s=50)
    out = tmp_path / "out"
    profile = write_profile(tmp_path / "unit.toml")
    args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
    child = start_child(bench_args(plan, out, *args), tmp_path)
    run_dir = staging_dir(out)
    # The first is the automatic power-on result (at 50 s it counts for the first heading):
    # two more, so that the bench has moved on from at least one MEASURE's result.
    wait_for_measurements(run_dir, 3)
    signal_child(child, signal.SIGKILL)
    assert child.returncode == -signal.SIGKILL

    # What the unit delivered, and when the bench moved on to the next measurement.
    frames = decoded_capture(run_dir / "capture-slot0.nbcap")
    measures = [t for t, way, frame in frames if way == "tx" and frame.msg_id == MsgId.MEASURE]
    results = [
        (t, decode_message(frame))
        for t, way, frame in frames
        if way == "rx" and frame.msg_id == MsgId.RESULT
    ]
    completed = {
        result.result_id
        for t, result in results
        if isinstance(result, ResultEvent)
        and ResultFlags.AUTO not in result.flags
        and any(sent > t for sent in measures)
    }
    assert len(completed) >= 1
    journaled = [m["result_id"] for m in journaled_measurements(run_dir)]
    assert completed <= set(journaled)
    assert not any(e["kind"] == "end" for e in journal_entries(run_dir))

    with sqlite3.connect(out / "results.sqlite") as db:
        in_db = {rid for (rid,) in db.execute("SELECT result_id FROM measurements")}
    assert completed <= in_db
    # The database is written just after the journal: the kill may fall in between, for the
    # last measurement only.
    assert in_db <= set(journaled) and len(set(journaled) - in_db) <= 1

    resume = ["run", "--resume", str(run_dir), "--no-progress", "--rerun", "off"]
    # Another unit on the slot now (its serial differs): the run cannot be completed with it.
    other = write_profile(tmp_path / "other.toml", serial="NF-0002")
    code, stderr = run_child([*resume, "--profile", str(other)], tmp_path)
    assert code == 3
    assert "another unit answers (serial 'NF-0002', expected 'NF-0001')" in one_line(stderr)
    assert journaled_measurements(run_dir)[: len(journaled)] == journaled_measurements(run_dir)

    code, stderr = run_child(resume, tmp_path)
    report, resumed_dir = the_report(out)
    assert resumed_dir == run_dir and report["complete"], stderr
    assert_good_unit_passed(code, report)
    assert sorted(orientation_indices(report)) == list(range(len(FIVE_HEADINGS)))
    kept = report["units"][0]["measurements"][: len(journaled)]
    assert [m["result_id"] for m in kept] == journaled
