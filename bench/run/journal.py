"""An append-only journal of a run: one JSON line per fact, flushed to disk as it happens.

The journal is what makes "nothing lost" true: a measurement is written and fsync'd here
before the table moves on, so a crash, a SIGKILL or a power cut keeps every result that
was measured, and `northbench run --resume` rebuilds the run from it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from bench.errors import BadInput

JOURNAL_NAME = "journal.jsonl"


class Journal:
    """Appends entries to `run_dir/journal.jsonl`, each one durable when append returns."""

    def __init__(self, run_dir: Path):
        self.path = run_dir / JOURNAL_NAME
        self._file = self.path.open("a", encoding="utf-8")

    def append(self, kind: str, **fields: Any) -> None:
        line = json.dumps({"kind": kind, **fields}, allow_nan=False, separators=(",", ":"))
        self._file.write(line + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


def read_journal(run_dir: Path) -> Iterator[Mapping[str, Any]]:
    """Every complete entry; a last line cut short by a crash is ignored, nothing else is."""
    path = run_dir / JOURNAL_NAME
    try:
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    except OSError as exc:
        raise BadInput(f"{path}: cannot read journal: {exc.strerror or exc}") from None
    for number, line in enumerate(lines, start=1):
        try:
            yield json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines) and not line.endswith("\n"):
                return
            raise BadInput(f"{path}: line {number}: not a journal entry") from None
