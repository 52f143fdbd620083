"""Both backends run the very same tests: every test taking `db_url` runs on SQLite and on a
real throwaway PostgreSQL server (skipped, with the reason, only where none is installed)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.db import ResultsDB, open_results_db
from tests.postgres_server import PostgresServer


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, empty database of each kind."""
    if request.param == "sqlite":
        return str(tmp_path / "results.sqlite")
    server: PostgresServer = request.getfixturevalue("postgres_server")
    return server.create_database()


@pytest.fixture
def db(db_url: str) -> Iterator[ResultsDB]:
    with open_results_db(db_url) as results:
        yield results
