"""The line view's first-pass yield from the results database: only a proven pass counts."""

from __future__ import annotations

import datetime as dt

from bench.db import open_results_db
from bench.station.history import line_view
from tests.db import sample_records as sample

DAY = dt.date(2024, 5, 1)


def test_a_unit_not_proven_is_not_a_first_pass(tmp_path):
    db_url = str(tmp_path / "results.sqlite")
    # First runs of the day: NF-1 passed, NF-2 was not proven (marginal), NF-3 failed; NF-2
    # passes its second run, which is no first pass.
    runs = [
        ("run-1", "2024-05-01T08:00:00Z", "NF-1", "pass"),
        ("run-2", "2024-05-01T09:00:00Z", "NF-2", "marginal"),
        ("run-3", "2024-05-01T10:00:00Z", "NF-3", "fail"),
        ("run-4", "2024-05-01T11:00:00Z", "NF-2", "pass"),
    ]
    with open_results_db(db_url) as db:
        for run_id, started, serial, verdict in runs:
            db.begin_run(sample.run_info(run_id, started))
            db.record_unit(run_id, sample.unit(serial))
            db.record_checks(run_id, serial, sample.checks(0.04), verdict=verdict)
            db.finish_run(run_id, verdict, started.replace(":00:00Z", ":30:00Z"))
    view = line_view(db_url, today=DAY)
    assert (view["units"], view["first_pass"], view["yield_pct"]) == (3, 1, 33.3)
