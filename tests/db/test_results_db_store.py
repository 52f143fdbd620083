"""Writing a run and reading it back, on SQLite and PostgreSQL alike."""

from __future__ import annotations

import csv
import io
import itertools
from dataclasses import replace
from datetime import UTC, date, datetime

import pytest
import sample_records as sample
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.db import ResultsDB, ResultsDBError, open_results_db
from bench.db.backend import connect_backend

SERIAL = "NF-0001"
NASTY_SERIALS = [
    "O'Brien\"1",
    "x'; DROP TABLE units; --",
    "../../etc/passwd",
    "<script>alert(1)</script>",
    "tab\tnew\nline\rbell\x07esc\x1b[2J\x7f",
    "%s %(name)s ? $1 :name",
    "  leading and trailing  ",
    "ünïcødé-序列号-🧭",
    "\\backslash\\",
]


def record_run(db: ResultsDB, run_id: str, started: str, serial: str = SERIAL) -> list[dict]:
    """A finished one-unit run with three measurements; returns the measurement records."""
    db.begin_run(sample.run_info(run_id, started))
    db.record_unit(run_id, sample.unit(serial))
    records = [
        sample.measurement(0, serial, truth_azimuth=10.0, measured_azimuth=10.031),
        sample.measurement(1, serial, truth_azimuth=179.99, measured_azimuth=-179.98),
        sample.measurement(2, serial, truth_azimuth=0.01, measured_azimuth=359.995),
    ]
    for record in records:
        db.record_measurement(run_id, serial, record)
    db.record_checks(run_id, serial, sample.checks(rms=0.04), verdict="pass")
    db.finish_run(run_id, "pass", "2024-05-01T11:00:00+00:00")
    return records


def test_round_trip_of_a_run(db: ResultsDB) -> None:
    record_run(db, "run-1", "2024-05-01T10:00:00+00:00")
    [row] = db.history()
    expected_info = sample.run_info("run-1", "2024-05-01T10:00:00+00:00")
    for key in ("station", "plan", "plan_sha256", "bench_version", "git_commit", "report_path"):
        assert row[key] == expected_info[key]
    assert row["run_id"] == "run-1"
    assert row["started"] == "2024-05-01T10:00:00.000000Z"
    assert row["finished"] == "2024-05-01T11:00:00.000000Z"
    assert (row["run_verdict"], row["verdict"]) == ("pass", "pass")
    assert (row["slot"], row["serial"], row["firmware"]) == (0, SERIAL, "NF-2.3.1")
    assert row["time_to_first_north_s"] == 118.25
    assert row["self_test_passed"] is True
    assert row["self_test_faults"] == []
    assert row["measurements"] == 3
    assert row["checks"] == sample.checks(rms=0.04)


def test_history_by_serial_and_since(db: ResultsDB) -> None:
    record_run(db, "may-1", "2024-05-01T10:00:00+00:00", serial="A")
    record_run(db, "may-2", "2024-05-02T10:00:00+00:00", serial="B")
    # 00:30 at UTC+02:00 is 22:30 UTC the day before: not "since 2024-05-03" in UTC.
    record_run(db, "may-3-local", "2024-05-03T00:30:00+02:00", serial="A")
    record_run(db, "may-3", "2024-05-03T08:00:00Z", serial="A")

    def run_ids(**query: object) -> list[str]:
        return [row["run_id"] for row in db.history(**query)]

    assert run_ids() == ["may-1", "may-2", "may-3-local", "may-3"]
    assert run_ids(serial="A") == ["may-1", "may-3-local", "may-3"]
    assert run_ids(serial="B") == ["may-2"]
    assert run_ids(since=date(2024, 5, 2)) == ["may-2", "may-3-local", "may-3"]
    assert run_ids(serial="A", since=date(2024, 5, 3)) == ["may-3"]
    assert run_ids(since=datetime(2024, 5, 2, 23, 0, tzinfo=UTC)) == ["may-3"]
    assert run_ids(serial="nobody") == []


def test_csv_export_parses_back_to_the_recorded_values(db: ResultsDB) -> None:
    records = record_run(db, "run-1", "2024-05-01T10:00:00+00:00")
    record_run(db, "other", "2024-05-01T12:00:00+00:00", serial="NF-0002")
    stream = io.StringIO(newline="")
    assert db.export_csv(stream, serial=SERIAL) == len(records)
    rows = list(csv.DictReader(io.StringIO(stream.getvalue(), newline="")))
    assert len(rows) == len(records)
    for row, record in zip(rows, records, strict=True):
        assert (row["run_id"], row["serial"], row["unit_verdict"]) == ("run-1", SERIAL, "pass")
        assert int(row["record_index"]) == record.index
        assert row["step"] == record.step
        assert int(row["result_id"]) == record.result_id
        assert float(row["truth_azimuth_deg"]) == record.truth["azimuth_deg"]
        assert float(row["measured_azimuth_deg"]) == record.measured["azimuth_deg"]
        assert float(row["error_azimuth_deg"]) == record.error["azimuth_deg"]
        assert float(row["reference_azimuth_deg"]) == record.reference["azimuth_deg"]
        assert float(row["predicted_sigma_deg"]) == record.predicted["sigma_deg"]
        assert float(row["measured_duration_ms"]) == record.measured["duration_ms"]
        # Same instant as the record's "+00:00" time, in the canonical UTC form.
        started = datetime.fromisoformat(row["started"])
        assert started == datetime.fromisoformat(record.started)


def test_rewriting_a_measurement_replaces_it(db: ResultsDB) -> None:
    records = record_run(db, "run-1", "2024-05-01T10:00:00+00:00")
    # A resumed run begins again and writes the same unit, index 1 corrected, and its checks.
    db.begin_run(sample.run_info("run-1", "2024-05-01T10:00:00+00:00"))
    db.record_unit("run-1", sample.unit(SERIAL, verdict="pass"))
    corrected = sample.measurement(1, SERIAL, truth_azimuth=179.99, measured_azimuth=179.95)
    db.record_measurement("run-1", SERIAL, corrected)
    db.record_measurement("run-1", SERIAL, records[2])
    db.record_checks("run-1", SERIAL, sample.checks(rms=0.05), verdict="pass")
    [row] = db.history()
    assert row["measurements"] == 3
    assert [check["value"] for check in row["checks"]] == [0.05, True]
    assert row["run_verdict"] == "pass"  # beginning again kept the finished run's verdict
    stream = io.StringIO(newline="")
    db.export_csv(stream)
    errors = [float(r["error_azimuth_deg"]) for r in csv.DictReader(io.StringIO(stream.getvalue()))]
    assert errors[1] == pytest.approx(179.95 - 179.99)


def test_a_failed_check_write_changes_nothing(db: ResultsDB) -> None:
    record_run(db, "run-1", "2024-05-01T10:00:00+00:00")
    nameless = {"value": 0.5, "outcome": "fail"}
    with pytest.raises(ValueError, match="name is required"):
        db.record_checks("run-1", SERIAL, [sample.checks(0.5)[0], nameless], verdict="fail")
    [row] = db.history()
    assert (row["verdict"], row["checks"]) == ("pass", sample.checks(rms=0.04))


def test_nasty_serials_are_data(db: ResultsDB) -> None:
    for number, serial in enumerate(NASTY_SERIALS):
        db.begin_run(sample.run_info(f"run-{number}", "2024-05-01T10:00:00Z", station=serial))
        db.record_unit(f"run-{number}", sample.unit(serial, firmware=serial))
        db.record_measurement(f"run-{number}", serial, sample.measurement(0, serial, 1.0, 1.01))
        checks = [{"name": serial, "value": 1.0, "outcome": "pass", "detail": serial}]
        db.record_checks(f"run-{number}", serial, checks, verdict="pass")
    for number, serial in enumerate(NASTY_SERIALS):
        [row] = db.history(serial=serial)
        assert (row["run_id"], row["serial"]) == (f"run-{number}", serial)
        assert (row["station"], row["firmware"]) == (serial, serial)
        assert row["checks"][0]["name"] == row["checks"][0]["detail"] == serial
        stream = io.StringIO(newline="")
        assert db.export_csv(stream, serial=serial) == 1
        [exported] = list(csv.DictReader(io.StringIO(stream.getvalue(), newline="")))
        assert exported["serial"] == serial
    assert len(db.history()) == len(NASTY_SERIALS)  # nothing was dropped or injected


_run_numbers = itertools.count()


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    serial=st.text(
        st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
        min_size=1,
        max_size=16,
    )
)
def test_any_text_serial_round_trips(db: ResultsDB, serial: str) -> None:
    # One database for all examples (hypothesis reuses the fixture): each example its own run.
    run_id = f"hyp-{next(_run_numbers)}"
    db.begin_run(sample.run_info(run_id, "2024-05-01T10:00:00Z"))
    db.record_unit(run_id, sample.unit(serial))
    assert serial in {row["serial"] for row in db.history(serial=serial)}


def test_nul_and_lone_surrogates_are_stored_as_escapes_alike_by_both_backends(
    db: ResultsDB,
) -> None:
    db.begin_run(sample.run_info("run-1", "2024-05-01T10:00:00Z"))
    db.record_unit("run-1", sample.unit("NF\x00-0001\udc80"))
    assert [row["serial"] for row in db.history()] == ["NF\\x00-0001\\udc80"]


def test_missing_optional_keys_are_null(db: ResultsDB) -> None:
    db.begin_run({"run_id": "bare", "started": "2024-05-01T10:00:00Z"})
    db.record_unit("bare", {"slot": 3, "serial": SERIAL})
    # A record has every key; what it holds may still be empty (a result with no angle).
    bare = replace(sample.measurement(0, SERIAL, 1.0, 1.0), measured={"azimuth_deg": float("nan")})
    db.record_measurement("bare", SERIAL, bare)
    [row] = db.history()
    assert (row["station"], row["verdict"], row["self_test_passed"]) == (None, None, None)
    stream = io.StringIO(newline="")
    db.export_csv(stream)
    [exported] = list(csv.DictReader(io.StringIO(stream.getvalue(), newline="")))
    assert exported["measured_azimuth_deg"] == exported["flags"] == ""


def test_calibration_is_stored_once_per_unit_and_run(db_url: str) -> None:
    estimate = {
        "eta_deg": 0.0123,
        "mu_deg": -0.0456,
        "sigma": {"eta_deg": 0.001, "mu_deg": 0.002},
        "crlb": {"eta_deg": 0.0009, "mu_deg": 0.0018},
        "crc32": 0xFFFFFFFF,  # above the 32-bit signed range
        "created": "2024-05-01T10:30:00Z",
        "verdict": "fail",
    }
    with open_results_db(db_url) as db:
        db.begin_run(sample.run_info("cal-1", "2024-05-01T10:00:00Z"))
        db.record_unit("cal-1", sample.unit(SERIAL))
        db.record_calibration("cal-1", SERIAL, estimate, written=False, checks=sample.checks(0.2))
        # Recorded again (the write came later): the row and its checks are replaced.
        estimate["verdict"] = "pass"
        db.record_calibration("cal-1", SERIAL, estimate, written=True, checks=sample.checks(0.04))
    backend = connect_backend(db_url)
    try:
        [row] = backend.query("SELECT * FROM calibrations")
        checks = backend.query(
            "SELECT name, value, limit_value, unit, outcome FROM calibration_checks"
            " ORDER BY position"
        )
        acceptance = backend.query("SELECT COUNT(*) AS n FROM checks")
    finally:
        backend.close()
    assert bool(row["written"]) is True and row["verdict"] == "pass"
    assert (row["eta_deg"], row["mu_sigma_deg"], row["eta_crlb_deg"]) == (0.0123, 0.002, 0.0009)
    assert row["crc32"] == 4294967295
    assert row["created"] == "2024-05-01T10:30:00.000000Z"
    assert checks == [
        {
            "name": "azimuth_rms",
            "value": 0.04,
            "limit_value": 0.1,
            "unit": "deg",
            "outcome": "pass",
        },
        {"name": "self_test", "value": None, "limit_value": None, "unit": None, "outcome": "pass"},
    ]
    # They are the calibration's, not the run's acceptance checks.
    assert acceptance == [{"n": 0}]


def test_unit_sightings_keep_first_and_latest(db_url: str) -> None:
    with open_results_db(db_url) as db:
        # Recorded out of order: a late import of an older run must not move last_seen back.
        for run_id, started, firmware in [
            ("b", "2024-05-02T00:00:00Z", "2.0"),
            ("a", "2024-05-01T00:00:00Z", "1.0"),
            ("c", "2024-05-03T00:00:00Z", "3.0"),
            ("old", "2024-04-01T00:00:00Z", "0.9"),
        ]:
            db.begin_run(sample.run_info(run_id, started))
            db.record_unit(run_id, sample.unit(SERIAL, firmware=firmware))
    backend = connect_backend(db_url)
    try:
        [row] = backend.query("SELECT first_seen, last_seen, firmware FROM units")
    finally:
        backend.close()
    assert row == {
        "first_seen": "2024-04-01T00:00:00.000000Z",
        "last_seen": "2024-05-03T00:00:00.000000Z",
        "firmware": "3.0",
    }


def test_writes_for_unknown_runs_and_units_fail(db: ResultsDB) -> None:
    with pytest.raises(ResultsDBError, match="never begun"):
        db.record_unit("ghost", sample.unit(SERIAL))
    with pytest.raises(ResultsDBError, match="never begun"):
        db.finish_run("ghost", "pass", "2024-05-01T10:00:00Z")
    db.begin_run(sample.run_info("run-1", "2024-05-01T10:00:00Z"))
    with pytest.raises(ResultsDBError, match="never recorded"):
        db.record_checks("run-1", SERIAL, sample.checks(0.01), verdict="pass")
    with pytest.raises(ResultsDBError):  # the foreign key to units
        db.record_measurement("run-1", SERIAL, sample.measurement(0, SERIAL, 1.0, 1.0))
    with pytest.raises(ValueError, match="unknown keys"):
        db.begin_run({"run_id": "x", "started": "2024-05-01T10:00:00Z", "operator": "me"})
    with pytest.raises(ValueError, match="ISO 8601"):
        db.begin_run({"run_id": "x", "started": "yesterday"})
