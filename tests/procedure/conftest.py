"""The run folder of each procedure test.

The journal fsyncs every fact, as it must; on a disk that is most of a fake run's time. On
Linux's RAM-backed /dev/shm the same journal, written and fsynced through the same calls,
costs nothing, so the run folders go there when the machine has it.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

RAM_FOLDER = Path("/dev/shm")


@pytest.fixture
def run_dir(tmp_path: Path) -> Iterator[Path]:
    if not RAM_FOLDER.is_dir():
        yield tmp_path
        return
    with tempfile.TemporaryDirectory(prefix="northbench-procedure-", dir=RAM_FOLDER) as folder:
        yield Path(folder)
