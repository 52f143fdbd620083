"""History and the line view, from the results database as `northbench results` reads it."""

from __future__ import annotations

import datetime as dt
from collections import Counter
from pathlib import Path
from typing import Any
from urllib.parse import quote

from bench.db.store import open_results_db
from bench.errors import BenchError
from bench.station.files import RUN_ID

HISTORY_ROWS = 50
# A unit not proven within its limits (`marginal`) did not pass: the guarded rule accepts
# only what it proves.
PASSED = ("pass",)


def history(db_url: str | Path, serial: str | None = None) -> list[dict[str, Any]] | None:
    """The last runs (one row per run and unit), newest first; None without a database."""
    try:
        with open_results_db(db_url, create=False) as db:
            rows = db.history(serial=serial or None)
    except BenchError:
        return None
    return list(reversed(rows))[:HISTORY_ROWS] if serial is None else list(reversed(rows))


def line_view(db_url: str | Path, today: dt.date | None = None) -> dict[str, Any]:
    """Today's units (UTC), the first-pass yield (units whose first run today passed, over
    today's units) and the checks that failed, with how often."""
    day = today or dt.datetime.now(dt.UTC).date()
    try:
        with open_results_db(db_url, create=False) as db:
            rows = db.history(since=day)
    except BenchError:
        rows = []
    first: dict[str, str | None] = {}
    failures: Counter[str] = Counter()
    for row in rows:  # oldest first
        if row["verdict"] is None:
            continue  # a run still going, or one that never judged this unit
        first.setdefault(row["serial"], row["verdict"])
        failures.update(c["name"] for c in row["checks"] if c["outcome"] in ("fail", "error"))
    passed = sum(verdict in PASSED for verdict in first.values())
    return {
        "day": day.isoformat(),
        "units": len(first),
        "first_pass": passed,
        "yield_pct": round(100.0 * passed / len(first), 1) if first else None,
        "failures": failures.most_common(),
    }


def report_link(out_dir: Path, run_id: str) -> str | None:
    """The station's URL of a run's report.html, if the run folder holds one."""
    if not RUN_ID.fullmatch(run_id):  # a database string is data: checked before a glob
        return None
    for report in sorted(out_dir.glob(f"*/{run_id}/report.html")):
        return f"/runs/{quote(report.parent.parent.name)}/{run_id}/report.html"
    return None
