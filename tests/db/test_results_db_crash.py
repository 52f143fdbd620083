"""A bench killed mid-run loses no measurement whose record_measurement had returned."""

from __future__ import annotations

import csv
import io
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from bench.db import open_results_db

# Writes measurements until killed, printing each index once record_measurement returned.
WRITER = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, sys.argv[2])
    import sample_records as sample
    from bench.db import open_results_db

    db = open_results_db(sys.argv[1])
    db.begin_run(sample.run_info("crash", "2024-05-01T10:00:00Z"))
    db.record_unit("crash", sample.unit("NF-0001"))
    print("ready", flush=True)
    index = 0
    while True:
        db.record_measurement("crash", "NF-0001", sample.measurement(index, "NF-0001", 1.0, 1.02))
        print(index, flush=True)
        index += 1
    """
)
ACKNOWLEDGED = 8


def test_a_killed_writer_keeps_every_acknowledged_measurement(db_url: str) -> None:
    open_results_db(db_url).close()  # migrate first, so the writer goes straight to work
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER, db_url, str(Path(__file__).parent)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert writer.stdout is not None
        assert writer.stdout.readline().strip() == "ready"
        acknowledged = [int(writer.stdout.readline()) for _ in range(ACKNOWLEDGED)]
        # No finish_run, no close, no commit of anything pending: the process just dies.
        os.kill(writer.pid, signal.SIGKILL)
    finally:
        writer.kill()
        writer.wait(timeout=10)
        if writer.stdout is not None:
            writer.stdout.close()

    with open_results_db(db_url) as db:
        [row] = db.history(serial="NF-0001")
        stream = io.StringIO(newline="")
        db.export_csv(stream)
    assert row["finished"] is None
    stored = [int(r["record_index"]) for r in csv.DictReader(io.StringIO(stream.getvalue()))]
    # The writer may have got further than what was read before the kill, never less far.
    assert set(acknowledged) <= set(stored)
    assert stored == list(range(len(stored))) and row["measurements"] == len(stored)
