"""The results database: what a run writes as it goes, and a serial number's history.

Every write is its own committed transaction (one statement in autocommit mode, or an
explicit transaction when it takes several), so a bench that crashes loses nothing it had
recorded; every write is an upsert on its natural key, so a resumed run may write the same
records again. Records follow docs/ARCHITECTURE.md ("Records").
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from datetime import date, datetime
from typing import TYPE_CHECKING, Any, TextIO

from bench.db.backend import Backend, ResultsDBError, connect_backend, describe_target
from bench.db.columns import (
    CALIBRATION_FIELDS,
    CHARACTERIZATION_FIELDS,
    CHECK_FIELDS,
    MEASUREMENT_FIELDS,
    flatten,
    from_json,
    now_utc,
    number,
    since_bound,
    text,
    to_json,
    utc_timestamp,
)
from bench.db.schema import migrate
from bench.errors import BadInput
from protocol.closing import Closing

if TYPE_CHECKING:
    from bench.run.checks import Check
    from bench.run.records import MeasurementRecord

RUN_KEYS = (
    "run_id",
    "started",
    "station",
    "plan",
    "plan_sha256",
    "bench_version",
    "git_commit",
    "report_path",
)
UNIT_KEYS = ("slot", "serial", "verdict", "time_to_first_north_s", "firmware", "self_test")

# A unit's first and last sighting are run start times; its firmware is the latest run's.
_UNIT_SEEN_SQL = """INSERT INTO units (serial, first_seen, last_seen, firmware)
VALUES (?, ?, ?, ?)
ON CONFLICT (serial) DO UPDATE SET
    first_seen = CASE WHEN excluded.first_seen < units.first_seen
        THEN excluded.first_seen ELSE units.first_seen END,
    firmware = CASE WHEN excluded.last_seen >= units.last_seen
        THEN COALESCE(excluded.firmware, units.firmware) ELSE units.firmware END,
    last_seen = CASE WHEN excluded.last_seen > units.last_seen
        THEN excluded.last_seen ELSE units.last_seen END"""

_HISTORY_SQL = """SELECT r.run_id, r.started, r.finished, r.verdict AS run_verdict, r.station,
    r.plan, r.plan_sha256, r.bench_version, r.git_commit, r.report_path,
    u.slot, u.serial, u.verdict, u.firmware, u.time_to_first_north_s,
    u.self_test_passed, u.self_test_faults,
    (SELECT COUNT(*) FROM measurements m
        WHERE m.run_id = u.run_id AND m.serial = u.serial) AS measurements
FROM run_units u JOIN runs r ON r.run_id = u.run_id"""

_HISTORY_CHECKS_SQL = """SELECT c.run_id, c.serial, c.record_json
FROM checks c JOIN runs r ON r.run_id = c.run_id"""

_MEASUREMENT_NAMES = tuple(name for name, _, _ in MEASUREMENT_FIELDS)
EXPORT_COLUMNS = (
    "run_id",
    "run_started",
    "station",
    "plan",
    "serial",
    "unit_verdict",
    "record_index",
    *_MEASUREMENT_NAMES,
)
_EXPORT_SQL = f"""SELECT m.run_id, r.started AS run_started, r.station, r.plan, m.serial,
    u.verdict AS unit_verdict, m.record_index, {", ".join(f"m.{n}" for n in _MEASUREMENT_NAMES)}
FROM measurements m JOIN runs r ON r.run_id = m.run_id
LEFT JOIN run_units u ON u.run_id = m.run_id AND u.serial = m.serial"""


def insert_sql(table: str, columns: Sequence[str]) -> str:
    """INSERT with one placeholder per column; identifiers are this module's constants only."""
    return f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({', '.join('?' * len(columns))})"


def upsert_sql(table: str, columns: Sequence[str], key: Sequence[str]) -> str:
    """INSERT ... ON CONFLICT (key) DO UPDATE SET every other column to the new value."""
    updates = ", ".join(f"{name} = excluded.{name}" for name in columns if name not in key)
    return f"{insert_sql(table, columns)} ON CONFLICT ({', '.join(key)}) DO UPDATE SET {updates}"


def _require_keys(what: str, given: Mapping[str, Any], allowed: Sequence[str]) -> None:
    """The run and unit dicts are this module's own API: an unknown key is a caller's bug."""
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise ValueError(f"{what}: unknown keys {unknown}; allowed: {list(allowed)}")


def _filters(serial: str | None, since: date | None, serial_column: str) -> tuple[str, list[Any]]:
    """A WHERE clause of constant text and its bound values; `since` is a UTC date."""
    conditions: list[str] = []
    params: list[Any] = []
    if serial is not None:
        conditions.append(f"{serial_column} = ?")
        params.append(serial)
    if since is not None:
        conditions.append("r.started >= ?")
        params.append(since_bound(since))
    return (" WHERE " + " AND ".join(conditions)) if conditions else "", params


class ResultsDB(Closing):
    """An open results database at the current schema version. Use `open_results_db`."""

    def __init__(self, backend: Backend) -> None:
        self._backend = backend

    def close(self) -> None:
        self._backend.close()

    def _run_started(self, run_id: str) -> str:
        rows = self._backend.query("SELECT started FROM runs WHERE run_id = ?", (run_id,))
        if not rows:
            raise ResultsDBError(f"run {run_id!r} was never begun")
        return rows[0]["started"]

    def begin_run(self, run_info: Mapping[str, Any]) -> str:
        """Record a run's identity (keys: RUN_KEYS; run_id and started required); its id.

        Beginning the same run again (a resume) updates these fields and keeps the verdict.
        """
        _require_keys("run_info", run_info, RUN_KEYS)
        if not run_info.get("run_id") or not run_info.get("started"):
            raise ValueError("run_info: run_id and started are required")
        run_id = str(run_info["run_id"])
        values = {key: text(run_info.get(key)) for key in RUN_KEYS}
        values["started"] = utc_timestamp(run_info["started"])
        self._backend.execute(upsert_sql("runs", RUN_KEYS, ("run_id",)), tuple(values.values()))
        return run_id

    def record_unit(self, run_id: str, unit: Mapping[str, Any]) -> None:
        """A unit on a slot of this run (keys: UNIT_KEYS; slot and serial required).

        `self_test` is `{passed: bool, faults: [names]}`. Call before its measurements.
        """
        _require_keys("unit", unit, UNIT_KEYS)
        serial, slot = unit.get("serial"), unit.get("slot")
        if not isinstance(serial, str) or not isinstance(slot, int):
            raise ValueError("unit: serial (str) and slot (int) are required")
        self_test = unit.get("self_test") or {}
        passed = self_test.get("passed")
        row = {
            "run_id": run_id,
            "slot": slot,
            "serial": serial,
            "verdict": text(unit.get("verdict")),
            "time_to_first_north_s": number(unit.get("time_to_first_north_s")),
            "firmware": text(unit.get("firmware")),
            "self_test_passed": None if passed is None else bool(passed),
            "self_test_faults": to_json(self_test.get("faults")),
        }
        with self._backend.transaction():
            started = self._run_started(run_id)
            self._backend.execute(_UNIT_SEEN_SQL, (serial, started, started, row["firmware"]))
            self._backend.execute(
                upsert_sql("run_units", tuple(row), ("run_id", "slot")), tuple(row.values())
            )

    def record_measurement(self, run_id: str, serial: str, record: MeasurementRecord) -> None:
        """One measurement record, committed at once; re-writing (run, serial, index) replaces.
        Its columns are read from its report.json form, which `record_json` keeps whole."""
        # Imported here: the records bring numpy, which `northbench results` never needs.
        from bench.run.records import to_json

        index = record.index
        if isinstance(index, bool) or not isinstance(index, int):
            raise ValueError(f"measurement record: index must be an int, not {index!r}")
        if record.serial != serial:
            raise ValueError(f"measurement record: serial {record.serial!r} != {serial!r}")
        row = {"run_id": run_id, "serial": serial, "record_index": index}
        row |= flatten(to_json(record), MEASUREMENT_FIELDS)
        sql = upsert_sql("measurements", tuple(row), ("run_id", "serial", "record_index"))
        self._backend.execute(sql, tuple(row.values()))

    def record_checks(
        self,
        run_id: str,
        serial: str,
        checks: Sequence[Check],
        verdict: str,
    ) -> None:
        """A unit's check records and verdict; they replace whatever this run had before."""
        with self._backend.transaction():
            changed = self._backend.execute(
                "UPDATE run_units SET verdict = ? WHERE run_id = ? AND serial = ?",
                (verdict, run_id, serial),
            )
            if changed == 0:
                raise ResultsDBError(f"unit {serial!r} was never recorded in run {run_id!r}")
            self._backend.execute(
                "DELETE FROM checks WHERE run_id = ? AND serial = ?", (run_id, serial)
            )
            self._insert_checks("checks", run_id, serial, checks)

    def _insert_checks(
        self, table: str, run_id: str, serial: str, checks: Sequence[Check | Mapping[str, Any]]
    ) -> None:
        """Check records (or their JSON, as a calibration document holds them) into `checks`
        or `calibration_checks` (this module's names only)."""
        from bench.run.records import to_json  # here, as in record_measurement

        for position, check in enumerate(checks):
            row = {"run_id": run_id, "serial": serial, "position": position}
            row |= flatten(to_json(check), CHECK_FIELDS)
            if row["name"] is None:
                raise ValueError(f"check record {position}: name is required")
            self._backend.execute(insert_sql(table, tuple(row)), tuple(row.values()))

    def finish_run(self, run_id: str, verdict: str, finished: str | datetime) -> None:
        changed = self._backend.execute(
            "UPDATE runs SET verdict = ?, finished = ? WHERE run_id = ?",
            (verdict, utc_timestamp(finished), run_id),
        )
        if changed == 0:
            raise ResultsDBError(f"run {run_id!r} was never begun")

    def record_calibration(
        self,
        run_id: str,
        serial: str,
        calibration: Mapping[str, Any],
        written: bool,
        checks: Sequence[Mapping[str, Any]] = (),
    ) -> None:
        """An eta / mu estimate (`eta_deg, mu_deg, sigma{eta_deg, mu_deg}, crlb{...}, crc32,
        created, verdict`), whether it was written to the unit and the calibration's own check
        records (they replace what this calibration had before); one per unit and run."""
        row = {"run_id": run_id, "serial": serial, "written": bool(written)}
        row |= flatten(calibration, CALIBRATION_FIELDS)
        row["created"] = row["created"] or now_utc()
        sql = upsert_sql("calibrations", tuple(row), ("run_id", "serial"))
        with self._backend.transaction():
            self._backend.execute(sql, tuple(row.values()))
            self._backend.execute(
                "DELETE FROM calibration_checks WHERE run_id = ? AND serial = ?", (run_id, serial)
            )
            self._insert_checks("calibration_checks", run_id, serial, checks)

    def record_characterization(
        self, run_id: str, serial: str, channel: str, record: Mapping[str, Any]
    ) -> None:
        """One channel's noise (a channel object of characterization.json, with `records`,
        `temperature_c` and `created`); one row per unit, run and channel."""
        ci = record.get("arw_ci_dpsh") or (None, None)
        bias = record.get("bias_instability_dph", record.get("bias_instability_g"))
        columns = {**record, "arw_ci_low_dpsh": ci[0], "arw_ci_high_dpsh": ci[1]}
        row = {"run_id": run_id, "serial": serial, "channel": channel}
        row |= flatten({**columns, "bias_instability": bias}, CHARACTERIZATION_FIELDS)
        row["record_json"] = to_json(dict(record))
        row["created"] = row["created"] or now_utc()
        sql = upsert_sql("characterizations", tuple(row), ("run_id", "serial", "channel"))
        self._backend.execute(sql, tuple(row.values()))

    def latest_azimuth_errors(self, serial: str, plan: str) -> tuple[str, list[float]] | None:
        """The azimuth errors of the unit's latest run of the named plan that has any: its
        run id and the errors of its orientation measurements; None if it never ran it."""
        rows = self._backend.query(
            """SELECT m.run_id, m.error_azimuth_deg FROM measurements m
            JOIN runs r ON r.run_id = m.run_id
            WHERE m.serial = ? AND r.plan = ? AND m.step = 'orientation'
                AND m.error_azimuth_deg IS NOT NULL
            ORDER BY r.started DESC, m.run_id, m.record_index""",
            (serial, plan),
        )
        if not rows:
            return None
        latest = rows[0]["run_id"]
        return latest, [row["error_azimuth_deg"] for row in rows if row["run_id"] == latest]

    def history(self, serial: str | None = None, since: date | None = None) -> list[dict[str, Any]]:
        """One dict per (run, unit), oldest first, with its `checks` (records) and the number
        of `measurements`; `since` is a UTC date (or an aware datetime) on the run's start."""
        where, params = _filters(serial, since, "u.serial")
        rows = self._backend.query(
            f"{_HISTORY_SQL}{where} ORDER BY r.started, r.run_id, u.slot", params
        )
        where, params = _filters(serial, since, "c.serial")
        checks: dict[tuple[str, str], list[Any]] = {}
        for check in self._backend.query(
            f"{_HISTORY_CHECKS_SQL}{where} ORDER BY c.run_id, c.serial, c.position", params
        ):
            checks.setdefault((check["run_id"], check["serial"]), []).append(
                from_json(check["record_json"])
            )
        for row in rows:
            passed = row["self_test_passed"]
            # SQLite hands BOOLEAN back as 0 / 1.
            row["self_test_passed"] = None if passed is None else bool(passed)
            row["self_test_faults"] = from_json(row["self_test_faults"])
            row["checks"] = checks.get((row["run_id"], row["serial"]), [])
        return rows

    def export_csv(
        self, stream: TextIO, serial: str | None = None, since: date | None = None
    ) -> int:
        """Every measurement (with its run and unit verdict) as CSV with a header row, in the
        column names of EXPORT_COLUMNS; NULL is an empty field. Returns the rows written."""
        where, params = _filters(serial, since, "m.serial")
        rows = self._backend.query(
            f"{_EXPORT_SQL}{where} ORDER BY r.started, m.run_id, m.serial, m.record_index",
            params,
        )
        writer = csv.writer(stream)
        writer.writerow(EXPORT_COLUMNS)
        writer.writerows([row[name] for name in EXPORT_COLUMNS] for row in rows)
        return len(rows)


def open_results_db(url_or_path: str | os.PathLike[str], *, create: bool = True) -> ResultsDB:
    """Connect (SQLite path or `postgresql://` URL) and migrate to the current schema.

    Raises BadInput (one line, password hidden) when the database cannot be opened or is not
    a results database this bench can use. `create=False` refuses a missing SQLite file.
    """
    shown = describe_target(url_or_path)
    try:
        backend = connect_backend(url_or_path, create=create)
    except ResultsDBError as exc:
        raise BadInput(f"cannot open results database {shown!r}: {exc}") from None
    try:
        migrate(backend)
    except ResultsDBError as exc:
        backend.close()
        raise BadInput(f"not a usable results database {shown!r}: {exc}") from None
    return ResultsDB(backend)
