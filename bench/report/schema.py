"""The report's JSON Schema (`northbench.report/1`), kept in the package and checked on write."""

from __future__ import annotations

import json
from collections.abc import Mapping
from functools import cache
from importlib.resources import files
from typing import Any

import jsonschema

SCHEMA_ID = "northbench.report/1"


@cache
def report_schema() -> dict[str, Any]:
    return json.loads(files("bench").joinpath("schemas/report-1.json").read_text("utf-8"))


def validate_report(report: Mapping[str, Any]) -> None:
    """Raise jsonschema.ValidationError if the report does not follow its schema."""
    validator = jsonschema.Draft202012Validator(
        report_schema(), format_checker=jsonschema.Draft202012Validator.FORMAT_CHECKER
    )
    validator.validate(report)
