"""The one place where SQLite and PostgreSQL differ: connecting, placeholders, transactions.

Every statement of the results database is written once, with `?` placeholders and SQL that
both engines accept (ON CONFLICT upserts, TEXT timestamps, DOUBLE PRECISION, BOOLEAN). A
`Backend` turns that text into its driver's dialect, binds the parameters (never formats
them into the SQL: serial numbers and other device strings are data) and wraps every driver
error into `ResultsDBError`, so callers need not import either driver.
"""

from __future__ import annotations

import contextlib
import os
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, ClassVar
from urllib.parse import urlsplit, urlunsplit

from bench.errors import RunAborted

POSTGRES_SCHEMES = ("postgresql://", "postgres://")


class ResultsDBError(RunAborted):
    """The results database refused or failed an operation (one line, driver detail kept);
    the run cannot store its results, so it ends as one that could not finish (exit 3)."""


def one_line(text: str) -> str:
    """Driver messages span lines (PostgreSQL adds hints); the bench prints one line."""
    return " ".join(text.split())


def storable_text(value: str) -> str:
    """Text as both engines can hold it: NUL and lone surrogates as visible escapes.

    PostgreSQL text cannot contain NUL and neither driver can encode a lone surrogate; SQLite
    would store both. A unit's strings are data and may hold anything: escaping them the same
    way in both backends keeps the two databases identical and the run going.
    """
    return value.replace("\x00", "\\x00").encode("utf-8", "backslashreplace").decode("utf-8")


def checked_params(params: Sequence[Any]) -> tuple[Any, ...]:
    """The parameters with every text made storable (see `storable_text`)."""
    return tuple(storable_text(v) if isinstance(v, str) else v for v in params)


class Backend(ABC):
    """A DB-API connection in autocommit mode; `transaction()` groups statements atomically."""

    dialect: ClassVar[str]

    def __init__(self, connection: Any, driver_error: type[Exception]) -> None:
        self._connection = connection
        self._driver_error = driver_error

    @contextlib.contextmanager
    def translated_errors(self) -> Iterator[None]:
        try:
            yield
        except self._driver_error as exc:
            raise ResultsDBError(one_line(str(exc))) from exc

    def native_sql(self, sql: str) -> str:
        """`sql` in the driver's parameter style; the statements here are written with `?`."""
        return sql

    def execute(self, sql: str, params: Sequence[Any] = ()) -> int:
        """Run one statement; returns the number of rows it changed."""
        values = checked_params(params)
        with (
            self.translated_errors(),
            contextlib.closing(self._connection.execute(self.native_sql(sql), values)) as cursor,
        ):
            return cursor.rowcount

    def query(self, sql: str, params: Sequence[Any] = ()) -> list[dict[str, Any]]:
        """Run one SELECT; each row as a dict keyed by column name."""
        values = checked_params(params)
        with (
            self.translated_errors(),
            contextlib.closing(self._connection.execute(self.native_sql(sql), values)) as cursor,
        ):
            names = [column[0] for column in cursor.description]
            return [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]

    @abstractmethod
    def transaction(self) -> contextlib.AbstractContextManager[None]:
        """Commit everything run inside on success, roll it all back on any exception."""

    @abstractmethod
    def lock_schema(self) -> None:
        """Inside a transaction: keep other openers out while the schema is migrated."""

    def close(self) -> None:
        with self.translated_errors():
            self._connection.close()


def describe_target(target: str | os.PathLike[str]) -> str:
    """The database as it may be printed: a PostgreSQL URL loses its password."""
    text = os.fspath(target)
    if not text.startswith(POSTGRES_SCHEMES):
        return text
    parts = urlsplit(text)
    if parts.password is None:
        return text
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@", 1)
    return urlunsplit(parts._replace(netloc=netloc))


def connect_backend(target: str | os.PathLike[str], *, create: bool = True) -> Backend:
    """A PostgreSQL URL (`postgresql://user@host:port/db`) or else a SQLite file path.

    `create=False` refuses a SQLite file that does not exist yet instead of making an empty one
    (a query for a mistyped path should fail, not answer "no runs").
    """
    text = os.fspath(target)
    if text.startswith(POSTGRES_SCHEMES):
        # Imported here so that the SQLite default never pays for loading psycopg.
        from bench.db.postgres_backend import PostgresBackend

        return PostgresBackend.connect(text)
    from bench.db.sqlite_backend import SqliteBackend

    path = Path(text)
    if not create and not path.is_file():
        raise ResultsDBError("no such file")
    return SqliteBackend.connect(path)
