"""Run processes: the station starts `northbench run` and never measures itself.

Each run is a process in its own session (process group), with its output in a log file, not
a pipe: the server's death closes nothing the run writes to, and a signal meant for the
server (Ctrl-C in its terminal) does not reach the run. Abort is what Ctrl-C does to a run:
SIGINT to its process group; the run stops the table and writes its partial report.
"""

from __future__ import annotations

import datetime as dt
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bench.station.runs import ensure_station_folder, process_alive


@dataclass
class RunCommand:
    """What every run of this station gets on its command line."""

    station: Path
    out_dir: Path
    db_url: str | None = None
    # Replace the recorded endpoints of a resumed run (an emulator has new ones).
    instruments: Sequence[str] = ()
    table: str | None = None
    children: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def start(self, plan: Path, serials: Sequence[str], operator: str | None) -> int:
        args = [str(plan), "--station", str(self.station)]
        for serial in serials:
            args.append(f"--serial={serial}")
        if operator:
            args.append(f"--operator={operator}")
        return self._spawn(args)

    def resume(self, run_dir: Path) -> int:
        args = ["--resume", str(run_dir)]
        args += [f"--instrument={port}" for port in self.instruments]
        if self.table:
            args.append(f"--table={self.table}")
        return self._spawn(args)

    def _spawn(self, args: list[str]) -> int:
        common = ["--out", str(self.out_dir), "--no-progress", "--station-answers"]
        if self.db_url:
            common.append(f"--db={self.db_url}")
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
        log = ensure_station_folder(self.out_dir) / f"run-{stamp}.log"
        with log.open("wb") as output:
            child = subprocess.Popen(
                [sys.executable, "-m", "bench.cli", "run", *args, *common],
                stdin=subprocess.DEVNULL,
                stdout=output,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.children.append(child)
        return child.pid

    def reap(self) -> None:
        """Collect the runs that ended, so that none lingers as a zombie."""
        self.children = [child for child in self.children if child.poll() is None]

    def busy(self) -> bool:
        self.reap()
        return bool(self.children)


def interrupt(pid: int | None) -> bool:
    """SIGINT to a run's process group, as Ctrl-C in its terminal; False if none runs."""
    if not process_alive(pid):
        return False
    assert pid is not None
    try:
        os.killpg(pid, signal.SIGINT) if os.getpgid(pid) == pid else os.kill(pid, signal.SIGINT)
    except ProcessLookupError:
        return False
    return True
