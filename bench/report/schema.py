"""The report's JSON Schema (`northbench.report/1`), kept in the package and checked on write."""

from __future__ import annotations

import json
from collections.abc import Mapping
from functools import cache
from importlib.resources import files
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import jsonschema

SCHEMA_ID = "northbench.report/1"


@cache
def report_schema() -> dict[str, Any]:
    return json.loads(files("bench").joinpath("schemas/report-1.json").read_text("utf-8"))


def _validator() -> jsonschema.Draft202012Validator:
    # Imported here: jsonschema takes a tenth of a second, which a run should not spend
    # before its first command (the reports are checked at its end).
    import jsonschema

    return jsonschema.Draft202012Validator(
        report_schema(), format_checker=jsonschema.Draft202012Validator.FORMAT_CHECKER
    )


def validate_report(report: Mapping[str, Any]) -> None:
    """Raise jsonschema.ValidationError if the report does not follow its schema."""
    _validator().validate(report)


def schema_problem(report: Mapping[str, Any]) -> str | None:
    """Where the report first departs from its schema, in one line; None if it follows it."""
    from jsonschema.exceptions import best_match

    error = best_match(_validator().iter_errors(report))
    if error is None:
        return None
    where = "/".join(str(part) for part in error.absolute_path) or "(top level)"
    return f"{where}: {error.message}"
