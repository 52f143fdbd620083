"""The report of `make run` keeps its keys and values through the restructuring of the bench:
the golden report was written by the code before it (tests/e2e/report_golden.py)."""

from __future__ import annotations

import json
from pathlib import Path

from report_golden import REPORT, make_run_report, normalized


def differences(before: object, after: object, where: str = "") -> list[str]:
    if isinstance(before, dict) and isinstance(after, dict):
        found = [f"{where}: key {k!r} lost" for k in before if k not in after]
        found += [f"{where}: key {k!r} new" for k in after if k not in before]
        found += [f"{where}: key order changed" for _ in [1] if list(before) != list(after)]
        for key in before.keys() & after.keys():
            found += differences(before[key], after[key], f"{where}.{key}")
        return found
    if isinstance(before, list) and isinstance(after, list):
        if len(before) != len(after):
            return [f"{where}: {len(before)} items before, {len(after)} now"]
        return [
            d
            for i, pair in enumerate(zip(before, after, strict=True))
            for d in differences(*pair, f"{where}[{i}]")
        ]
    return [] if before == after else [f"{where}: {before!r} before, {after!r} now"]


def test_make_run_report_has_the_same_keys_and_values_as_before(tmp_path: Path) -> None:
    before = json.loads(REPORT.read_text())
    after = normalized(make_run_report(tmp_path / "reports"))
    assert differences(before, after) == []
