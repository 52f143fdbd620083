"""The run's records as types: a measurement, a unit and the run (a check is `Check`).

Their fields are report.json's keys in report.json's order. `to_json` is the one place that
turns a record into the report's JSON; `measurement_from_json`, `unit_from_json` and
`run_from_json` are the strict readers back (journal, resume, a run folder on disk): a key
that is not a field, or a field with no key, is an error at once, naming the key.

Nested values the ICD names field by field (the commanded, table and truth angles, the
RESULT as measured, the errors, the prediction, the RAW means, a calibration, a self-test
report, the decision) stay plain JSON objects of those names: a type for each would repeat
the ICD and the JSON Schema without checking more. Lists are tuples, so a record is a value.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from functools import cache
from typing import Any, TypeVar

from bench.report.schema import SCHEMA_ID
from bench.run.checks import Check

JSON = dict[str, Any]
Angles = dict[str, float]
Record = TypeVar("Record")

# Field metadata: `absent` keys are left out of the JSON when None (they were never set:
# only orientation measurements have `retry`), `of` names the record type of a nested field.
_ABSENT = "absent_when_none"
_OF = "record_type"


# An optional key: None is written as no key at all, as report.json has always done.
OPTIONAL = {_ABSENT: True}


@cache
def field_names(record_type: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(record_type))


class RecordError(ValueError):
    """A record's JSON does not have exactly the record's keys."""


@dataclass(frozen=True, slots=True)
class MeasurementRecord:
    """One result of one unit, judged (`Sequencer.evaluate`)."""

    index: int  # the unit's measurements before this one
    step: str  # orientation, motion or tilt_alarm
    # The orientation's place in the plan's list (0 first, whatever order the table visits
    # them in); -1 for the motion step, -2 for the tilt alarm. With `step` and `repeat`, what
    # resume matches a measurement by: the angles alone may repeat in a plan.
    orientation_index: int
    orientation: Angles  # commanded
    repeat: int
    slot: int
    serial: str
    started: str
    finished: str
    result_id: int
    table: Angles  # read back before the measurement
    truth: Angles
    measured: JSON  # the RESULT: angles, latitude_deg, duration_ms, flags, sigma_deg
    reference: Angles | None  # the bench's recomputation from RAW (a valid result only)
    error: JSON  # measured minus truth; firmware_arithmetic_deg: measured minus reference
    predicted: JSON
    raw: list[JSON] | None
    calibration: JSON | None
    # Optional keys, left out when None. `retry`: earlier results of this unit at this
    # orientation and repeat, `extra`: taken after its decision (both the orientation step
    # only); `automatic`: its power-on result stands for this one; `table_after`: the table
    # read back after the result, `table_moved`: it had moved (a still table only).
    attempts: int | None = field(default=None, metadata=OPTIONAL)
    retry: int | None = field(default=None, metadata=OPTIONAL)
    extra: bool | None = field(default=None, metadata=OPTIONAL)
    automatic: bool | None = field(default=None, metadata=OPTIONAL)
    table_after: Angles | None = field(default=None, metadata=OPTIONAL)
    table_moved: bool | None = field(default=None, metadata=OPTIONAL)


@dataclass(frozen=True, slots=True)
class UnitRecord:
    """A unit's entry in the report: identity, measurements, checks and verdict."""

    slot: int
    port: str
    serial: str
    firmware: str
    capabilities: tuple[str, ...]
    boot_ids: tuple[int, ...]
    verdict: str
    time_to_first_north_s: float | None
    first_north: JSON | None
    latitude_range: str | None
    measuring: bool
    self_test: JSON
    calibration: JSON | None
    measurements: tuple[MeasurementRecord, ...] = field(metadata={_OF: MeasurementRecord})
    statistics: JSON
    decision: JSON | None
    checks: tuple[Check, ...] = field(metadata={_OF: Check})
    events: tuple[JSON, ...]
    link: JSON


@dataclass(frozen=True, slots=True)
class RunRecord:
    """report.json: the run's header (from the journal's first entry), its end and units."""

    schema: str
    run_id: str
    command: str
    started: str
    bench: JSON
    station: JSON
    plan: JSON
    emulator: JSON | None
    operator: str | None
    scanned_serials: list[str] | None
    verdict: str
    complete: bool
    finished: str | None
    wall_s: float
    error: str | None
    skipped: tuple[JSON, ...]
    prompts: tuple[JSON, ...]
    units: tuple[UnitRecord, ...] = field(metadata={_OF: UnitRecord})
    timeline: tuple[JSON, ...]


# The header's keys (the journal's header entry holds exactly these): the run record's from
# `run_id` to `scanned_serials`; the rest is the run's end, its units and timeline.
_RUN_KEYS = field_names(RunRecord)
HEADER_KEYS = _RUN_KEYS[_RUN_KEYS.index("run_id") : _RUN_KEYS.index("scanned_serials") + 1]


def to_json(value: Any) -> Any:
    """A record (or a list of them) as report.json has it; plain JSON passes through."""
    if is_dataclass(value) and not isinstance(value, type):
        document = {}
        for f in fields(value):
            item = getattr(value, f.name)
            if item is None and f.metadata.get(_ABSENT):
                continue
            document[f.name] = to_json(item)
        return document
    if isinstance(value, list | tuple):
        return [to_json(item) for item in value]
    if isinstance(value, Mapping):
        return {key: to_json(item) for key, item in value.items()}
    return value


@cache
def required_names(record_type: type) -> tuple[str, ...]:
    """The keys every JSON of this record has (the others are optional: left out when None)."""
    return tuple(f.name for f in fields(record_type) if not f.metadata.get(_ABSENT))


def _check_keys(
    document: Any, names: tuple[str, ...], required: tuple[str, ...], where: str
) -> None:
    """RecordError unless `document` is an object with only `names` and every `required`."""
    if not isinstance(document, Mapping):
        raise RecordError(f"{where}: a JSON object expected, got {type(document).__name__}")
    unknown = [key for key in document if key not in names]
    if unknown:
        raise RecordError(f"{where}: unknown key {unknown[0]!r}")
    missing = [key for key in required if key not in document]
    if missing:
        raise RecordError(f"{where}: missing key {missing[0]!r}")


def _from_json(record_type: type[Record], document: Any, where: str) -> Record:
    _check_keys(document, field_names(record_type), required_names(record_type), where)
    values: dict[str, Any] = {}
    for f in fields(record_type):
        if f.name not in document:
            continue
        value = document[f.name]
        nested = f.metadata.get(_OF)
        if nested is not None:
            value = tuple(
                _from_json(nested, item, f"{where}.{f.name}[{i}]") for i, item in enumerate(value)
            )
        elif isinstance(value, list) and _is_tuple(f):
            value = tuple(value)
        values[f.name] = value
    return record_type(**values)


def _is_tuple(f: Any) -> bool:
    return isinstance(f.type, str) and f.type.startswith("tuple[")


def measurement_from_json(document: Any, where: str = "measurement") -> MeasurementRecord:
    return _from_json(MeasurementRecord, document, where)


def check_from_json(document: Any, where: str = "check") -> Check:
    return _from_json(Check, document, where)


def unit_from_json(document: Any, where: str = "unit") -> UnitRecord:
    return _from_json(UnitRecord, document, where)


def run_from_json(document: Any, where: str = "report") -> RunRecord:
    record = _from_json(RunRecord, document, where)
    if record.schema != SCHEMA_ID:
        raise RecordError(f"{where}: schema {record.schema!r} is not {SCHEMA_ID!r}")
    return record


def header_from_json(document: Any, where: str = "header") -> JSON:
    """The journal's header entry, checked key by key like a record."""
    _check_keys(document, HEADER_KEYS, HEADER_KEYS, where)
    return {key: document[key] for key in HEADER_KEYS}
