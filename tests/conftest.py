"""Fixtures shared by every test folder: the throwaway PostgreSQL server and a quiet rerun."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.postgres_server import PostgresServer, running_server, unavailable_reason
from tests.system_services import unavailable


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """A real PostgreSQL server on 127.0.0.1 for the session; skipped only if not installed."""
    reason = unavailable_reason()
    if reason is not None:
        unavailable(reason)
    with running_server() as server:
        yield server


@pytest.fixture(autouse=True)
def _rerun_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """rerun-sdk writes analytics settings under the home config folders: keep them in tmp."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg-config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg-data"))
