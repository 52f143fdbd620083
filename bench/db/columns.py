"""Records (docs/ARCHITECTURE.md, "Records") flattened into column values, and back.

A column holds what a line engineer filters or plots in SQL; the full record is kept beside
it as JSON text, so nothing a later bench version wants is ever lost. Optional keys may be
missing at any depth: their columns are NULL.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Callable, Mapping
from datetime import UTC, date, datetime
from typing import Any

# One fixed width in UTC, so that comparing the TEXT columns compares the instants.
TIMESTAMP_FORMAT = "%Y-%m-%dT%H:%M:%S.%fZ"


def utc_timestamp(value: str | datetime | None) -> str | None:
    """An ISO 8601 time (string or datetime) as the canonical UTC text; naive means UTC."""
    if value is None:
        return None
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError:
            raise ValueError(f"not an ISO 8601 time: {value!r}") from None
    if value.tzinfo is None:
        # The records' times are UTC by contract; a missing offset is that UTC, not local.
        value = value.replace(tzinfo=UTC)
    return value.astimezone(UTC).strftime(TIMESTAMP_FORMAT)


def now_utc() -> str:
    return datetime.now(UTC).strftime(TIMESTAMP_FORMAT)


def since_bound(since: date) -> str:
    """The lower bound for `started >= ?`: a date is its UTC midnight, a datetime itself."""
    if isinstance(since, datetime):
        return str(utc_timestamp(since))
    # "2024-05-01" sorts before every canonical time of that day and after the day before.
    return since.isoformat()


def number(value: Any) -> float | None:
    """A real number as float. NaN becomes NULL: SQLite stores it so, PostgreSQL would not."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    result = float(value)
    return None if math.isnan(result) else result


def integer(value: Any) -> int | None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return None
    return int(value)


def text(value: Any) -> str | None:
    return None if value is None else str(value)


def to_json(value: Any) -> str | None:
    """JSON text; ensure_ascii escapes NUL and lone surrogates, so any record can be stored."""
    return None if value is None else json.dumps(value, ensure_ascii=True)


def from_json(value: str | None) -> Any:
    return None if value is None else json.loads(value)


def nested(record: Mapping[str, Any], path: tuple[str, ...]) -> Any:
    """`record[a][b]...`, or None as soon as a level is missing or not a mapping."""
    value: Any = record
    for key in path:
        if not isinstance(value, Mapping):
            return None
        value = value.get(key)
    return value


Field = tuple[str, tuple[str, ...], Callable[[Any], Any]]

# Measurement columns after the key (run_id, serial, record_index), in table order.
MEASUREMENT_FIELDS: tuple[Field, ...] = (
    ("step", ("step",), text),
    ("repeat", ("repeat",), integer),
    ("slot", ("slot",), integer),
    ("orientation_azimuth_deg", ("orientation", "azimuth_deg"), number),
    ("orientation_pitch_deg", ("orientation", "pitch_deg"), number),
    ("orientation_roll_deg", ("orientation", "roll_deg"), number),
    ("truth_azimuth_deg", ("truth", "azimuth_deg"), number),
    ("truth_pitch_deg", ("truth", "pitch_deg"), number),
    ("truth_roll_deg", ("truth", "roll_deg"), number),
    ("measured_azimuth_deg", ("measured", "azimuth_deg"), number),
    ("measured_pitch_deg", ("measured", "pitch_deg"), number),
    ("measured_roll_deg", ("measured", "roll_deg"), number),
    ("measured_latitude_deg", ("measured", "latitude_deg"), number),
    ("measured_duration_ms", ("measured", "duration_ms"), number),
    ("measured_sigma_deg", ("measured", "sigma_deg"), number),
    ("flags", ("measured", "flags"), to_json),
    ("reference_azimuth_deg", ("reference", "azimuth_deg"), number),
    ("error_azimuth_deg", ("error", "azimuth_deg"), number),
    ("error_pitch_deg", ("error", "pitch_deg"), number),
    ("error_roll_deg", ("error", "roll_deg"), number),
    ("error_firmware_arithmetic_deg", ("error", "firmware_arithmetic_deg"), number),
    ("predicted_mean_deg", ("predicted", "mean_deg"), number),
    ("predicted_sigma_deg", ("predicted", "sigma_deg"), number),
    ("result_id", ("result_id",), integer),
    ("started", ("started",), utc_timestamp),
    ("finished", ("finished",), utc_timestamp),
)

CALIBRATION_FIELDS: tuple[Field, ...] = (
    ("eta_deg", ("eta_deg",), number),
    ("mu_deg", ("mu_deg",), number),
    ("eta_sigma_deg", ("sigma", "eta_deg"), number),
    ("mu_sigma_deg", ("sigma", "mu_deg"), number),
    ("eta_crlb_deg", ("crlb", "eta_deg"), number),
    ("mu_crlb_deg", ("crlb", "mu_deg"), number),
    ("crc32", ("crc32",), integer),
    ("created", ("created",), utc_timestamp),
    ("verdict", ("verdict",), text),
)

CHARACTERIZATION_FIELDS: tuple[Field, ...] = (
    ("arw_dpsh", ("arw_dpsh",), number),
    ("arw_ci_low_dpsh", ("arw_ci_low_dpsh",), number),
    ("arw_ci_high_dpsh", ("arw_ci_high_dpsh",), number),
    ("rrw_dphph", ("rrw_dphph",), number),
    ("white_noise_g", ("white_noise_g",), number),
    ("bias_instability", ("bias_instability",), number),
    ("records", ("records",), integer),
    ("temperature_c", ("temperature_c",), number),
    ("created", ("created",), utc_timestamp),
)

CHECK_FIELDS: tuple[Field, ...] = (
    ("name", ("name",), text),
    ("value", ("value",), number),
    ("limit_value", ("limit",), number),
    ("comparison", ("comparison",), text),
    ("unit", ("unit",), text),
    ("outcome", ("outcome",), text),
    ("detail", ("detail",), text),
)


def flatten(record: Mapping[str, Any], fields: tuple[Field, ...]) -> dict[str, Any]:
    """Column name to value for each field, then the whole record as `record_json`."""
    columns = {name: convert(nested(record, path)) for name, path, convert in fields}
    columns["record_json"] = to_json(dict(record))
    return columns
