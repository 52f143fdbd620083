"""Shared constants and lookups of the end-to-end tests."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PLANS = ROOT / "fixtures" / "plans"
UNITS = ROOT / "fixtures" / "units"
STATIONS = ROOT / "fixtures" / "stations"
# Fast enough for CI, slow enough that the host's scheduling stays far below the unit's timings.
E2E_TIME_SCALE = "300"


def run_reports(out: Path) -> list[dict]:
    reports = [json.loads(path.read_text()) for path in out.glob("*/*/report.json")]
    return sorted(reports, key=lambda report: report["started"])


def check(report: dict, slot: int, name: str) -> dict:
    unit = next(u for u in report["units"] if u["slot"] == slot)
    return next(c for c in unit["checks"] if c["name"] == name)
