"""A throwaway PostgreSQL server for the results-database tests.

The tests must exercise the real server, not a mock: PostgreSQL's typing, NUL handling and
transaction rules differ from SQLite's, and those differences are what the adapter exists for.
The server lives in a temporary directory, listens on 127.0.0.1 and a unix socket in that
directory only, trusts local connections and is removed at teardown.

PostgreSQL refuses to run as root, so when the tests run as root the server programs run as the
unprivileged `postgres` system user that the distribution package creates.
"""

from __future__ import annotations

import contextlib
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import psycopg

# Debian and Ubuntu keep the server programs out of PATH, one directory per major version.
DEBIAN_GLOB = "/usr/lib/postgresql/*/bin"
SERVER_USER = "postgres"
SUPERUSER = "bench"


def find_server_bin() -> Path | None:
    """The directory holding initdb and pg_ctl, newest version first; None if not installed."""
    candidates = sorted(Path("/").glob(DEBIAN_GLOB.lstrip("/")), key=_major_version, reverse=True)
    for directory in candidates:
        if (directory / "initdb").is_file() and (directory / "pg_ctl").is_file():
            return directory
    on_path = shutil.which("initdb")
    if on_path and shutil.which("pg_ctl"):
        return Path(on_path).parent
    return None


def _major_version(bin_dir: Path) -> int:
    name = bin_dir.parent.name
    return int(name) if name.isdigit() else 0


def unavailable_reason() -> str | None:
    """Why no server can be started here, or None when one can."""
    if find_server_bin() is None:
        return "PostgreSQL server programs not installed (Debian: apt-get install postgresql)"
    if os.geteuid() == 0:
        try:
            pwd.getpwnam(SERVER_USER)
        except KeyError:
            return f"running as root and no {SERVER_USER!r} user to run PostgreSQL as"
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class PostgresServer:
    """One server process; `url(dbname)` gives a psycopg URL, `create_database` a fresh one."""

    def __init__(self, bin_dir: Path, directory: Path, port: int) -> None:
        self.bin_dir = bin_dir
        self.directory = directory
        self.port = port
        self._created = 0

    @property
    def data_dir(self) -> Path:
        return self.directory / "data"

    def url(self, dbname: str) -> str:
        return f"postgresql://{SUPERUSER}@127.0.0.1:{self.port}/{dbname}"

    def create_database(self) -> str:
        """A new empty database, so every test starts from nothing; returns its URL."""
        self._created += 1
        name = f"test_{self._created}"
        with psycopg.connect(self.url("postgres"), autocommit=True) as admin:
            admin.execute(f"CREATE DATABASE {name}")  # name built from a counter, not input
        return self.url(name)

    def _run(self, *args: str) -> None:
        command = [str(self.bin_dir / args[0]), *args[1:]]
        if os.geteuid() == 0:
            command = ["runuser", "-u", SERVER_USER, "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
        if done.returncode != 0:
            log = self.directory / "server.log"
            tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
            raise RuntimeError(f"{args[0]} failed: {done.stderr.strip()}\n{tail}")

    def start(self) -> None:
        if os.geteuid() == 0:
            account = pwd.getpwnam(SERVER_USER)
            os.chown(self.directory, account.pw_uid, account.pw_gid)
        self._run(
            "initdb",
            "-D",
            str(self.data_dir),
            "-U",
            SUPERUSER,
            "--auth=trust",
            "--no-sync",
            "--encoding=UTF8",
            "--locale=C",
        )
        # -F: no fsync; the tests kill clients, never this server, so durability is not at stake.
        options = f"-k {self.directory} -h 127.0.0.1 -p {self.port} -F"
        self._run(
            "pg_ctl",
            "start",
            "-w",
            "-D",
            str(self.data_dir),
            "-l",
            str(self.directory / "server.log"),
            "-o",
            options,
        )

    def stop(self) -> None:
        if (self.data_dir / "postmaster.pid").exists():
            self._run("pg_ctl", "stop", "-w", "-m", "immediate", "-D", str(self.data_dir))


@contextlib.contextmanager
def running_server() -> Iterator[PostgresServer]:
    """Start a server in a new temporary directory; stop it and delete everything afterwards."""
    bin_dir = find_server_bin()
    if bin_dir is None:
        raise RuntimeError(unavailable_reason())
    directory = Path(tempfile.mkdtemp(prefix="northbench-pg-"))
    server = PostgresServer(bin_dir, directory, _free_port())
    try:
        server.start()
        yield server
    finally:
        try:
            server.stop()
        finally:
            shutil.rmtree(directory, ignore_errors=True)
