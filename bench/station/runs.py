"""The run folders as the station sees them: which runs exist, and each one's state.

This is the station's only reader of run records. It builds the run's state with the run
engine's own `RunState.apply` from `journal.jsonl`, so the page shows exactly what the report
will say. A run lives in `OUT/.staging/<run-id>/` while it runs and moves to
`OUT/<serial>/<run-id>/` when its report is written; the follower keeps the journal open, so
the move does not lose it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.config.plan import Plan, load_plan
from bench.errors import BadInput
from bench.run.journal import JOURNAL_NAME
from bench.run.state import RunState

STATION_FOLDER = ".station"
# A run writes the line naming its process right after its header; a journal without one
# that has not changed for this long is a run that died before it.
PROCESS_RECORD_S = 10.0  # the server's own files (logs, the emulated station) in OUT


def run_folders(out_dir: Path) -> list[Path]:
    """Every run folder under `out_dir` (running ones first), newest run first."""
    # pathlib's "*" matches dot-names too: this finds OUT/.staging/<run-id> as well.
    found = out_dir.glob(f"*/*/{JOURNAL_NAME}")
    folders = [path.parent for path in found if path.parent.parent.name != STATION_FOLDER]
    # A run id starts with its UTC start time, so its name sorts by age.
    return sorted(folders, key=lambda folder: folder.name, reverse=True)


def process_alive(pid: int | None) -> bool:
    """True while `pid` is a live (not zombie) northbench process."""
    if pid is None:
        return False
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        command = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    state = stat.rsplit(")", 1)[-1].split()[0]
    return state not in ("Z", "X") and b"bench" in command


@dataclass
class FollowedRun:
    """One run, read from its journal as it grows."""

    journal: Path
    state: RunState = field(default_factory=RunState)
    pid: int | None = None
    plan: Plan | None = None
    _file: Any = None
    _partial: bytes = b""

    @property
    def run_id(self) -> str:
        return self.journal.parent.name

    def poll(self) -> bool:
        """Apply what the run wrote since the last poll; True if anything was new."""
        if self._file is None:
            self._file = self.journal.open("rb")
        data = self._file.read()
        if not data:
            return False
        lines = (self._partial + data).split(b"\n")
        self._partial = lines.pop()  # a line still being written
        for line in lines:
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue  # never from a run; a hand-edited journal is not the station's to fix
            if entry.get("kind") == "process":
                self.pid = entry.get("pid")
            try:
                self.state.apply(entry)
            except (KeyError, TypeError, ValueError):
                continue
        if self.plan is None and self.state.header:
            self.plan = _plan_of(self.journal.parent)
        return True

    def folder(self, out_dir: Path) -> Path | None:
        """Where the run is now: its staging folder while it runs, its final one after."""
        if self.journal.exists():
            return self.journal.parent
        moved = sorted(out_dir.glob(f"*/{self.run_id}/{JOURNAL_NAME}"))
        if moved:
            self.journal = moved[0]
            return moved[0].parent
        return None

    @property
    def ended(self) -> bool:
        return self.state.finished is not None

    def status(self) -> str:
        """running, waiting (for the operator), interrupted (Abort, Ctrl-C, a killed
        process), stopped (the run could not go on: a link lost, a wrong unit), or done."""
        if self.ended:
            if self.state.complete:
                return "done"
            return "interrupted" if "interrupted" in (self.state.error or "") else "stopped"
        if self.pid is None and time.time() - self._mtime() < PROCESS_RECORD_S:
            return "running"  # its header is written, the line naming its process comes next
        if not process_alive(self.pid):
            return "interrupted"  # the run's process died without its end (SIGKILL, power)
        return "waiting" if open_prompt(self.state) else "running"

    def _mtime(self) -> float:
        try:
            return self.journal.stat().st_mtime
        except OSError:
            return 0.0

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


def open_prompt(state: RunState) -> dict[str, Any] | None:
    return next((p for p in reversed(state.prompts) if p["button"] is None), None)


def _plan_of(run_dir: Path) -> Plan | None:
    try:
        return load_plan(run_dir / "plan.toml")
    except BadInput:
        return None


def newest_run(out_dir: Path) -> FollowedRun | None:
    folders = run_folders(out_dir)
    if not folders:
        return None
    run = FollowedRun(folders[0] / JOURNAL_NAME)
    try:
        run.poll()
    except OSError:
        return None
    return run


def report_of(run_dir: Path | None) -> Path | None:
    """report.html of a run that has written its report."""
    if run_dir is None:
        return None
    path = run_dir / "report.html"
    return path if path.is_file() else None


def ensure_station_folder(out_dir: Path) -> Path:
    """OUT/.station: the server's own files, beside the runs but never taken for one."""
    folder = out_dir / STATION_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    return folder
