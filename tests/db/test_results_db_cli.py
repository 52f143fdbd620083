"""`northbench results`: the table, the CSV and the one-line errors with exit code 2."""

from __future__ import annotations

import csv
import io
import socket
from pathlib import Path

import pytest
import sample_records as sample

from bench.db import open_results_db
from bench.db.cli import main

EVIL = "EVIL\x1b[2J\x07"


def populate(db_url: str) -> None:
    with open_results_db(db_url) as db:
        for run_id, started, serial, rms in [
            ("run-a", "2024-05-01T10:00:00Z", "NF-0001", 0.04),
            ("run-b", "2024-05-02T10:00:00Z", "NF-0002", 0.02),
            ("run-c", "2024-05-03T10:00:00Z", "NF-0001", 0.25),
            ("run-d", "2024-05-03T11:00:00Z", EVIL, 0.01),
        ]:
            db.begin_run(sample.run_info(run_id, started))
            db.record_unit(run_id, sample.unit(serial))
            db.record_measurement(run_id, serial, sample.measurement(0, serial, 5.0, 5.04))
            db.record_measurement(run_id, serial, sample.measurement(1, serial, 95.0, 94.99))
            verdict = "pass" if rms <= 0.1 else "fail"
            db.record_checks(run_id, serial, sample.checks(rms), verdict=verdict)
            db.finish_run(run_id, verdict, started.replace("10:00", "10:30"))


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_history_table_of_one_serial(db_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    populate(db_url)
    code, out, err = run_cli(capsys, "--db", db_url, "--serial", "NF-0001")
    assert (code, err) == (0, "")
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["run", "started", "(UTC)"]
    unit_lines = [line for line in lines[1:] if not line.startswith(" ")]
    assert [line.split()[0] for line in unit_lines] == ["run-a", "run-c"]
    assert unit_lines[0].split()[1:3] == ["2024-05-01", "10:00:00"]
    assert "fail" in unit_lines[1].split()
    assert "    azimuth_rms: 0.25 deg (<= 0.1 deg) fail" in lines
    assert "NF-0002" not in out


def test_since_filters_and_terminal_control_is_escaped(
    db_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    populate(db_url)
    code, out, _ = run_cli(capsys, "--db", db_url, "--since", "2024-05-03")
    assert code == 0
    assert [line.split()[0] for line in out.splitlines()[1:] if not line.startswith(" ")] == [
        "run-c",
        "run-d",
    ]
    assert "\x1b" not in out and "\x07" not in out
    assert "EVIL\\x1b[2J\\x07" in out


def test_csv_export_on_stdout(db_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    populate(db_url)
    code, out, _ = run_cli(capsys, "--db", db_url, "--export", "csv", "--serial", EVIL)
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out, newline="")))
    assert [(r["run_id"], r["serial"], r["record_index"]) for r in rows] == [
        ("run-d", EVIL, "0"),
        ("run-d", EVIL, "1"),
    ]
    assert [float(r["measured_azimuth_deg"]) for r in rows] == [5.04, 94.99]


def test_no_history_is_not_an_error(db_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    populate(db_url)
    code, out, _ = run_cli(capsys, "--db", db_url, "--serial", "NF-9999")
    assert (code, out) == (0, "no runs recorded for serial NF-9999\n")


def assert_one_line_error(err: str, *expected: str) -> None:
    assert err.count("\n") == 1 and "Traceback" not in err
    for text in expected:
        assert text in err


def test_bad_since_names_the_option(db_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    populate(db_url)
    code, out, err = run_cli(capsys, "--db", db_url, "--since", "2024-13-45")
    assert (code, out) == (2, "")
    assert_one_line_error(err, "--since", "'2024-13-45'")


def test_missing_and_invalid_sqlite_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nothing-here.sqlite"
    code, _, err = run_cli(capsys, "--db", str(missing))
    assert code == 2
    assert_one_line_error(err, "--db", str(missing))
    assert not missing.exists()  # a query does not create an empty database

    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"this is not a database\n" * 200)
    code, _, err = run_cli(capsys, "--db", str(garbage))
    assert code == 2
    assert_one_line_error(err, "--db", str(garbage))


def test_unreachable_postgresql_hides_the_password(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as probe:  # a port nothing listens on: bound, never listening
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
        url = f"postgresql://bench:s3cret@127.0.0.1:{port}/results"
        code, _, err = run_cli(capsys, "--db", url)
    assert code == 2
    assert_one_line_error(err, "--db", f"postgresql://bench:***@127.0.0.1:{port}/results")
    assert "s3cret" not in err
