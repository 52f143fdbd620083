"""An append-only journal of a run: one JSON line per fact, flushed to disk as it happens.

The journal is what makes "nothing lost" true: a measurement is written and fsync'd here
before the table moves on, so a crash, a SIGKILL or a power cut keeps every result that
was measured, and `northbench run --resume` rebuilds the run from it.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from bench.errors import BadInput
from bench.run.records import to_json
from bench.run.state import RunState

JOURNAL_NAME = "journal.jsonl"


class Journal:
    """Appends entries to `run_dir/journal.jsonl`, each one durable when append returns."""

    def __init__(self, run_dir: Path):
        self.path = run_dir / JOURNAL_NAME
        self._file = self.path.open("a", encoding="utf-8")

    def append(self, kind: str, **fields: Any) -> None:
        entry = {"kind": kind, **fields}
        line = json.dumps(entry, allow_nan=False, separators=(",", ":"), default=to_json)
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


class JournaledState:
    """The run's state, changed only by facts that reach the journal first.

    Every writer of the run (the session, the sequencer, the unit threads) records through
    `record`: the lock keeps the threads' lines whole and in the order the state saw them, and
    `hold` (the signal handler's) keeps a signal from splitting a line from its state change.
    """

    def __init__(
        self,
        journal: Journal,
        state: RunState,
        hold: Callable[[], AbstractContextManager[None]] = contextlib.nullcontext,
    ):
        self.journal = journal
        self.state = state
        self._hold = hold
        self._lock = threading.Lock()

    def record(self, kind: str, **fields: Any) -> None:
        with self._lock, self._hold():
            self.journal.append(kind, **fields)
            self.state.apply({"kind": kind, **fields})
