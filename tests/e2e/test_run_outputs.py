"""Every output of one run, read back by an independent reader and tied to one run id.

The recording is read with rerun's own RrdReader and checked with `rerun rrd verify`; the
JUnit file with ElementTree; the database with sqlite3 or psycopg directly, not through the
bench's own store.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import psycopg
import pytest
from e2e_helpers import UNITS

pytestmark = pytest.mark.e2e


# rerun-sdk installs its CLI beside the interpreter: without it the recording goes unverified.
RERUN_CLI = Path(sys.executable).with_name("rerun")


def scalar_series(path: Path, entity: str) -> list[float]:
    """The values logged at `entity`, in measurement order, read back from the .rrd file."""
    from rerun.chunk import RrdReader

    rows: list[tuple[int, float]] = []
    for chunk in RrdReader(path).stream():
        if str(chunk.entity_path).lstrip("/") != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        indexes = batch.column("measurement").to_pylist()
        values = batch.column("Scalars:scalars").to_pylist()
        rows += [(i, v[0]) for i, v in zip(indexes, values, strict=True)]
    return [value for _, value in sorted(rows)]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict, Path]:
    """One quick run shared by the checks below (a run costs seconds, the checks nothing)."""
    from e2e_helpers import E2E_TIME_SCALE, PLANS, run_reports

    from bench.cli import main

    out = tmp_path_factory.mktemp("outputs") / "reports"
    code = main(
        [
            "run",
            str(PLANS / "quick.toml"),
            "--emulate",
            "--profile",
            str(UNITS / "good.toml"),
            "--time-scale",
            E2E_TIME_SCALE,
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    (report,) = run_reports(out)
    return code, report, next(out.glob(f"*/{report['run_id']}"))


def test_the_recording_verifies_and_holds_the_reports_errors(finished_run):
    _, report, run_dir = finished_run
    rrd = run_dir / "run.rrd"
    assert RERUN_CLI.is_file(), f"rerun-sdk's CLI is missing: {RERUN_CLI}"
    verified = subprocess.run(
        [str(RERUN_CLI), "rrd", "verify", str(rrd)], capture_output=True, timeout=60
    )
    assert verified.returncode == 0, verified.stderr.decode()
    from rerun.chunk import RrdReader

    (recording,) = RrdReader(rrd).recordings()
    assert (recording.application_id, recording.recording_id) == ("northbench", report["run_id"])
    logged = scalar_series(rrd, "units/0/error/azimuth_deg")
    expected = [m["error"]["azimuth_deg"] for m in report["units"][0]["measurements"]]
    assert logged == pytest.approx([e for e in expected if e is not None], abs=1e-12)


def test_the_html_report_and_junit_name_the_same_run(finished_run):
    _, report, run_dir = finished_run
    html = (run_dir / "report.html").read_text()
    assert report["run_id"] in html and "PASS" in html.upper()
    suites = ET.parse(run_dir / "junit.xml").getroot().findall("testsuite")
    assert len(suites) == len(report["units"])
    cases = suites[0].findall("testcase")
    assert [c.get("name") for c in cases] == [c["name"] for c in report["units"][0]["checks"]]


def test_the_sqlite_database_has_the_run_and_every_measurement(finished_run):
    _, report, run_dir = finished_run
    database = run_dir.parents[1] / "results.sqlite"
    with sqlite3.connect(database) as connection:
        (verdict,) = connection.execute(
            "SELECT verdict FROM runs WHERE run_id = ?", (report["run_id"],)
        ).fetchone()
        (count,) = connection.execute(
            "SELECT count(*) FROM measurements WHERE run_id = ?", (report["run_id"],)
        ).fetchone()
    assert verdict == report["verdict"]
    assert count == len(report["units"][0]["measurements"])


def test_a_station_line_writes_the_same_rows_to_postgresql(bench_run, postgres_server):
    url = postgres_server.create_database()
    code, report, _ = bench_run("--db", url, "--rerun", "off", plan="quick.toml")
    assert code == 0
    with psycopg.connect(url) as connection:
        verdict = connection.execute(
            "SELECT verdict FROM runs WHERE run_id = %s", (report["run_id"],)
        ).fetchone()[0]
        count = connection.execute(
            "SELECT count(*) FROM measurements WHERE run_id = %s", (report["run_id"],)
        ).fetchone()[0]
    assert verdict == "pass"
    assert count == len(report["units"][0]["measurements"])
