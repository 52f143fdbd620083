"""PostgreSQL through psycopg 3: one database shared by the stations of a production line."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import psycopg

from bench.db.backend import Backend, ResultsDBError, one_line

CONNECT_TIMEOUT_S = 10
# Any constant shared by every bench; it names the advisory lock that serialises migrations.
SCHEMA_LOCK_KEY = 0x6E6F7274  # "nort"


class PostgresBackend(Backend):
    dialect = "postgresql"

    @classmethod
    def connect(cls, url: str) -> PostgresBackend:
        try:
            connection = psycopg.connect(url, autocommit=True, connect_timeout=CONNECT_TIMEOUT_S)
        except psycopg.Error as exc:
            raise ResultsDBError(one_line(str(exc))) from exc
        return cls(connection, psycopg.Error)

    def native_sql(self, sql: str) -> str:
        # psycopg's placeholder is %s, so a literal % must be doubled first.
        return sql.replace("%", "%%").replace("?", "%s")

    @contextlib.contextmanager
    def transaction(self) -> Iterator[None]:
        with self.translated_errors(), self._connection.transaction():
            yield

    def lock_schema(self) -> None:
        # Two stations starting at once must not both create the tables.
        self.execute("SELECT pg_advisory_xact_lock(?)", (SCHEMA_LOCK_KEY,))
