"""SQLite through the standard library: the default database of a single station."""

from __future__ import annotations

import contextlib
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path

from bench.db.backend import Backend, ResultsDBError, one_line

# A second process (a `northbench results` query during a run) may hold the file briefly.
BUSY_TIMEOUT_S = 10.0
# Pause between attempts to switch a new file to WAL while another opener holds it.
WAL_RETRY_INTERVAL_S = 0.01


class SqliteBackend(Backend):
    dialect = "sqlite"

    @classmethod
    def connect(cls, path: Path) -> SqliteBackend:
        # isolation_level=None: autocommit, so that transactions are exactly the explicit ones.
        # check_same_thread=False: a run's unit threads share the connection; the run's
        # observer group serialises every call, so no two threads use it at once.
        try:
            connection = sqlite3.connect(
                path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
            )
        except sqlite3.Error as exc:
            raise ResultsDBError(one_line(str(exc))) from exc
        backend = cls(connection, sqlite3.Error)
        try:
            # Foreign keys are off in SQLite unless every connection asks for them.
            backend.execute("PRAGMA foreign_keys = ON")
            _switch_to_wal(connection)
        except BaseException:
            backend.close()
            raise
        return backend

    @contextlib.contextmanager
    def transaction(self) -> Iterator[None]:
        # IMMEDIATE takes the write lock now, so two writers wait instead of deadlocking later.
        self.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            with self.translated_errors():
                self._connection.rollback()
            raise
        with self.translated_errors():
            self._connection.commit()

    def lock_schema(self) -> None:
        """Nothing to do: the transaction's BEGIN IMMEDIATE already holds the write lock."""


def _switch_to_wal(connection: sqlite3.Connection) -> None:
    """Put the file in WAL mode, waiting up to BUSY_TIMEOUT_S for other openers.

    WAL lets readers query while a run writes; synchronous stays FULL, so a committed
    measurement survives a crash of the bench or of the machine. Switching a new file needs
    its exclusive lock, and when two openers both hold the shared lock and ask for it, SQLite
    answers one of them "database is locked" at once instead of calling the busy handler
    (it would be a deadlock). So the pragma is retried here until the deadline.
    """
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            connection.execute("PRAGMA journal_mode = WAL").close()
            return
        except sqlite3.Error as exc:
            # The primary result code; the extended ones (BUSY_RECOVERY, ...) are busy too.
            locked = getattr(exc, "sqlite_errorcode", 0) & 0xFF == sqlite3.SQLITE_BUSY
            if not locked or time.monotonic() >= deadline:
                raise ResultsDBError(one_line(str(exc))) from exc
        time.sleep(WAL_RETRY_INTERVAL_S)
