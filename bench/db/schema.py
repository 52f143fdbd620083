"""The results database's schema as an ordered list of migrations, applied on open.

A released migration is never edited: a station's database at version N is brought to the
current version by running N+1, N+2, ... in one transaction, so it ends either fully migrated
or untouched. The statements are plain SQL that SQLite and PostgreSQL both accept.
Times are canonical UTC text (see `columns.TIMESTAMP_FORMAT`), so they compare as text.
"""

from __future__ import annotations

from dataclasses import dataclass

from bench.db.backend import Backend, ResultsDBError
from bench.db.columns import now_utc


@dataclass(frozen=True)
class Migration:
    version: int
    description: str
    statements: tuple[str, ...]


MIGRATIONS: tuple[Migration, ...] = (
    Migration(
        1,
        "units, runs, run units, measurements, checks, calibrations",
        (
            """CREATE TABLE units (
                serial TEXT PRIMARY KEY,
                first_seen TEXT NOT NULL,
                last_seen TEXT NOT NULL,
                firmware TEXT
            )""",
            """CREATE TABLE runs (
                run_id TEXT PRIMARY KEY,
                started TEXT NOT NULL,
                finished TEXT,
                verdict TEXT,
                station TEXT,
                plan TEXT,
                plan_sha256 TEXT,
                bench_version TEXT,
                git_commit TEXT,
                report_path TEXT
            )""",
            """CREATE TABLE run_units (
                run_id TEXT NOT NULL REFERENCES runs (run_id),
                slot INTEGER NOT NULL,
                serial TEXT NOT NULL REFERENCES units (serial),
                verdict TEXT,
                time_to_first_north_s DOUBLE PRECISION,
                firmware TEXT,
                self_test_passed BOOLEAN,
                self_test_faults TEXT,
                PRIMARY KEY (run_id, slot)
            )""",
            """CREATE TABLE measurements (
                run_id TEXT NOT NULL REFERENCES runs (run_id),
                serial TEXT NOT NULL REFERENCES units (serial),
                record_index INTEGER NOT NULL,
                step TEXT,
                repeat INTEGER,
                slot INTEGER,
                orientation_azimuth_deg DOUBLE PRECISION,
                orientation_pitch_deg DOUBLE PRECISION,
                orientation_roll_deg DOUBLE PRECISION,
                truth_azimuth_deg DOUBLE PRECISION,
                truth_pitch_deg DOUBLE PRECISION,
                truth_roll_deg DOUBLE PRECISION,
                measured_azimuth_deg DOUBLE PRECISION,
                measured_pitch_deg DOUBLE PRECISION,
                measured_roll_deg DOUBLE PRECISION,
                measured_latitude_deg DOUBLE PRECISION,
                measured_duration_ms DOUBLE PRECISION,
                measured_sigma_deg DOUBLE PRECISION,
                flags TEXT,
                reference_azimuth_deg DOUBLE PRECISION,
                error_azimuth_deg DOUBLE PRECISION,
                error_pitch_deg DOUBLE PRECISION,
                error_roll_deg DOUBLE PRECISION,
                error_firmware_arithmetic_deg DOUBLE PRECISION,
                predicted_mean_deg DOUBLE PRECISION,
                predicted_sigma_deg DOUBLE PRECISION,
                result_id BIGINT,
                started TEXT,
                finished TEXT,
                record_json TEXT NOT NULL,
                PRIMARY KEY (run_id, serial, record_index)
            )""",
            """CREATE TABLE checks (
                run_id TEXT NOT NULL REFERENCES runs (run_id),
                serial TEXT NOT NULL REFERENCES units (serial),
                position INTEGER NOT NULL,
                name TEXT NOT NULL,
                value DOUBLE PRECISION,
                limit_value DOUBLE PRECISION,
                comparison TEXT,
                outcome TEXT,
                detail TEXT,
                record_json TEXT NOT NULL,
                PRIMARY KEY (run_id, serial, position)
            )""",
            """CREATE TABLE calibrations (
                run_id TEXT NOT NULL REFERENCES runs (run_id),
                serial TEXT NOT NULL REFERENCES units (serial),
                eta_deg DOUBLE PRECISION,
                mu_deg DOUBLE PRECISION,
                eta_sigma_deg DOUBLE PRECISION,
                mu_sigma_deg DOUBLE PRECISION,
                eta_crlb_deg DOUBLE PRECISION,
                mu_crlb_deg DOUBLE PRECISION,
                written BOOLEAN NOT NULL,
                crc32 BIGINT,
                created TEXT NOT NULL,
                record_json TEXT NOT NULL,
                PRIMARY KEY (run_id, serial)
            )""",
        ),
    ),
    Migration(
        2,
        "indexes for a unit's history and for date ranges",
        (
            # The primary keys start with run_id; asking for one serial would scan every run.
            "CREATE INDEX run_units_by_serial ON run_units (serial)",
            "CREATE INDEX measurements_by_serial ON measurements (serial)",
            "CREATE INDEX checks_by_serial ON checks (serial)",
            "CREATE INDEX runs_by_started ON runs (started)",
        ),
    ),
    Migration(
        3,
        "the physical unit of a check's value and limit",
        # Check records carry `unit` (deg, s, ...); without it a value in SQL is ambiguous.
        ("ALTER TABLE checks ADD COLUMN unit TEXT",),
    ),
    Migration(
        4,
        "a calibration's own checks and verdict",
        # A calibration run's acceptance checks (in `checks`) judge the unit before it was
        # calibrated; the calibration is judged by its own checks, in the same columns.
        (
            "ALTER TABLE calibrations ADD COLUMN verdict TEXT",
            """CREATE TABLE calibration_checks (
                run_id TEXT NOT NULL,
                serial TEXT NOT NULL,
                position INTEGER NOT NULL,
                name TEXT NOT NULL,
                value DOUBLE PRECISION,
                limit_value DOUBLE PRECISION,
                comparison TEXT,
                unit TEXT,
                outcome TEXT,
                detail TEXT,
                record_json TEXT NOT NULL,
                PRIMARY KEY (run_id, serial, position),
                FOREIGN KEY (run_id, serial) REFERENCES calibrations (run_id, serial)
            )""",
            "CREATE INDEX calibration_checks_by_serial ON calibration_checks (serial)",
        ),
    ),
    Migration(
        5,
        "characterizations: each sensor channel's noise from its Allan deviation",
        (
            # One row per channel (gyro_x, gyro_y, accel_x, accel_y); `bias_instability` is
            # in the channel's unit (deg/h for a gyro, g for an accelerometer).
            """CREATE TABLE characterizations (
                run_id TEXT NOT NULL REFERENCES runs (run_id),
                serial TEXT NOT NULL REFERENCES units (serial),
                channel TEXT NOT NULL,
                arw_dpsh DOUBLE PRECISION,
                arw_ci_low_dpsh DOUBLE PRECISION,
                arw_ci_high_dpsh DOUBLE PRECISION,
                rrw_dphph DOUBLE PRECISION,
                white_noise_g DOUBLE PRECISION,
                bias_instability DOUBLE PRECISION,
                records INTEGER,
                temperature_c DOUBLE PRECISION,
                created TEXT NOT NULL,
                record_json TEXT NOT NULL,
                PRIMARY KEY (run_id, serial, channel)
            )""",
            "CREATE INDEX characterizations_by_serial ON characterizations (serial)",
        ),
    ),
)

LATEST_VERSION = MIGRATIONS[-1].version

_VERSION_TABLE = """CREATE TABLE IF NOT EXISTS schema_version (
    version INTEGER PRIMARY KEY,
    description TEXT NOT NULL,
    applied TEXT NOT NULL
)"""


def current_version(backend: Backend) -> int:
    """The version the database is at; 0 for a new, empty one."""
    backend.execute(_VERSION_TABLE)
    rows = backend.query("SELECT MAX(version) AS version FROM schema_version")
    return rows[0]["version"] or 0


def migrate(backend: Backend, up_to: int = LATEST_VERSION) -> int:
    """Apply the missing migrations up to `up_to` atomically; returns the version reached."""
    with backend.transaction():
        backend.lock_schema()
        version = current_version(backend)
        if version > LATEST_VERSION:
            raise ResultsDBError(
                f"schema version {version} is newer than this bench knows ({LATEST_VERSION})"
            )
        for migration in MIGRATIONS[version:up_to]:
            for statement in migration.statements:
                backend.execute(statement)
            backend.execute(
                "INSERT INTO schema_version (version, description, applied) VALUES (?, ?, ?)",
                (migration.version, migration.description, now_utc()),
            )
            version = migration.version
    return version
