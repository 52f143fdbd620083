"""Schema versions: a version-1 database is migrated, a newer one is refused."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
import sample_records as sample

from bench.db import ResultsDBError, open_results_db
from bench.db.backend import Backend, connect_backend
from bench.db.schema import LATEST_VERSION, MIGRATIONS, migrate
from bench.errors import BadInput


def index_names(backend: Backend) -> set[str]:
    if backend.dialect == "sqlite":
        rows = backend.query("SELECT name FROM sqlite_master WHERE type = 'index'")
        return {row["name"] for row in rows}
    rows = backend.query("SELECT indexname AS name FROM pg_indexes WHERE schemaname = 'public'")
    return {row["name"] for row in rows}


def test_versions_are_consecutive_from_one() -> None:
    # migrate() slices MIGRATIONS by version, which holds only for 1, 2, 3, ...
    assert [m.version for m in MIGRATIONS] == list(range(1, len(MIGRATIONS) + 1))
    assert len(MIGRATIONS) >= 3


def test_a_version_1_database_is_migrated_with_its_data(db_url: str) -> None:
    backend = connect_backend(db_url)
    try:
        assert migrate(backend, up_to=1) == 1
        # What a version-1 bench wrote: a run, its unit, one check without a `unit` column.
        backend.execute(
            "INSERT INTO runs (run_id, started, verdict) VALUES (?, ?, ?)",
            ("old-run", "2023-01-02T03:04:05.000000Z", "fail"),
        )
        backend.execute(
            "INSERT INTO units (serial, first_seen, last_seen, firmware) VALUES (?, ?, ?, ?)",
            ("NF-0001", "2023-01-02T03:04:05.000000Z", "2023-01-02T03:04:05.000000Z", "1.0"),
        )
        backend.execute(
            "INSERT INTO run_units (run_id, slot, serial, verdict) VALUES (?, ?, ?, ?)",
            ("old-run", 1, "NF-0001", "fail"),
        )
        backend.execute(
            "INSERT INTO checks (run_id, serial, position, name, value, outcome, record_json)"
            " VALUES (?, ?, ?, ?, ?, ?, ?)",
            ("old-run", "NF-0001", 0, "azimuth_rms", 0.2, "fail", '{"name": "azimuth_rms"}'),
        )
        with pytest.raises(ResultsDBError):
            backend.query("SELECT unit FROM checks")  # the column version 3 adds
        assert "run_units_by_serial" not in index_names(backend)
    finally:
        backend.close()

    with open_results_db(db_url) as db:
        [old] = db.history(serial="NF-0001")
        assert (old["run_id"], old["verdict"], old["slot"]) == ("old-run", "fail", 1)
        assert old["checks"] == [{"name": "azimuth_rms"}]
        db.begin_run(sample.run_info("new-run", "2024-05-01T10:00:00Z"))
        db.record_unit("new-run", sample.unit("NF-0001"))
        db.record_checks("new-run", "NF-0001", sample.checks(0.04), verdict="pass")

    backend = connect_backend(db_url)
    try:
        versions = backend.query("SELECT version FROM schema_version ORDER BY version")
        assert [row["version"] for row in versions] == list(range(1, LATEST_VERSION + 1))
        units = backend.query("SELECT run_id, unit FROM checks WHERE position = 0 ORDER BY run_id")
        assert units == [{"run_id": "new-run", "unit": "deg"}, {"run_id": "old-run", "unit": None}]
        assert {"run_units_by_serial", "measurements_by_serial", "runs_by_started"} <= (
            index_names(backend)
        )
    finally:
        backend.close()


def test_a_version_3_calibration_gains_a_verdict_column_and_a_checks_table(db_url: str) -> None:
    backend = connect_backend(db_url)
    try:
        assert migrate(backend, up_to=3) == 3
        backend.execute(
            "INSERT INTO runs (run_id, started) VALUES (?, ?)",
            ("old-cal", "2023-01-02T03:04:05.000000Z"),
        )
        backend.execute(
            "INSERT INTO units (serial, first_seen, last_seen) VALUES (?, ?, ?)",
            ("NF-0001", "2023-01-02T03:04:05.000000Z", "2023-01-02T03:04:05.000000Z"),
        )
        backend.execute(
            "INSERT INTO calibrations (run_id, serial, eta_deg, written, created, record_json)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            ("old-cal", "NF-0001", 0.3, True, "2023-01-02T03:10:00.000000Z", "{}"),
        )
        with pytest.raises(ResultsDBError):
            backend.query("SELECT * FROM calibration_checks")
    finally:
        backend.close()

    open_results_db(db_url).close()
    backend = connect_backend(db_url)
    try:
        [old] = backend.query("SELECT eta_deg, verdict FROM calibrations")
        assert old == {"eta_deg": 0.3, "verdict": None}
        assert backend.query("SELECT * FROM calibration_checks") == []
        assert "calibration_checks_by_serial" in index_names(backend)
    finally:
        backend.close()


def test_opening_again_changes_nothing(db_url: str) -> None:
    for _ in range(3):
        open_results_db(db_url).close()
    backend = connect_backend(db_url)
    try:
        rows = backend.query("SELECT COUNT(*) AS n FROM schema_version")
    finally:
        backend.close()
    assert rows == [{"n": LATEST_VERSION}]


def test_simultaneous_first_opens_migrate_once(db_url: str) -> None:
    # Stations of a line starting together on a new database must not race to create tables.
    failures: list[BaseException] = []

    def open_once() -> None:
        try:
            open_results_db(db_url).close()
        except BaseException as exc:
            failures.append(exc)

    threads = [threading.Thread(target=open_once) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    assert failures == []


def test_new_sqlite_files_opened_at_once_all_open_in_wal_mode(tmp_path: Path) -> None:
    # Switching a new file to WAL needs its exclusive lock, and SQLite answers a second opener
    # "database is locked" at once rather than wait; one round hits that only now and then, so
    # many fresh files are opened by threads released together.
    rounds, openers = 150, 4
    failures: list[BaseException] = []
    for round_index in range(rounds):
        path = tmp_path / f"results-{round_index}.sqlite"
        start = threading.Barrier(openers)

        def open_once(path: Path = path, start: threading.Barrier = start) -> None:
            start.wait()
            try:
                open_results_db(path).close()
            except BaseException as exc:
                failures.append(exc)

        threads = [threading.Thread(target=open_once) for _ in range(openers)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=30)
        backend = connect_backend(path, create=False)
        try:
            assert backend.query("PRAGMA journal_mode") == [{"journal_mode": "wal"}]
        finally:
            backend.close()
    assert failures == []


def test_a_newer_schema_is_refused(db_url: str) -> None:
    open_results_db(db_url).close()
    backend = connect_backend(db_url)
    try:
        backend.execute(
            "INSERT INTO schema_version (version, description, applied) VALUES (?, ?, ?)",
            (LATEST_VERSION + 1, "from the future", "2030-01-01T00:00:00.000000Z"),
        )
    finally:
        backend.close()
    with pytest.raises(BadInput, match=f"schema version {LATEST_VERSION + 1} is newer"):
        open_results_db(db_url)
