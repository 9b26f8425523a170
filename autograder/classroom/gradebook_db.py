"""A PostgreSQL server for the gradebook, for grading a class in parallel.

nbgrader keeps its gradebook through SQLAlchemy at ``CourseDirectory.db_url``: SQLite by
default (``gradebook.db``), which is fine for one grader at a time and not safe under
several writers at once. A course that grades in parallel points ``db_url`` at a
PostgreSQL database instead (``python -m autograder.classroom --db-url
postgresql://USER:PASSWORD@HOST/DB``). For the demo and the tests, :class:`PostgresServer`
starts a private server in a folder of its own:

    with PostgresServer() as server:
        server.url   # postgresql://postgres@127.0.0.1:PORT/gradebook

It uses the server programs of the Debian package ``postgresql`` (found on PATH or in
``/usr/lib/postgresql/VERSION/bin``); ``make test`` installs the package where it runs
as root. PostgreSQL refuses to run as root, so a root caller runs it as the system user
``postgres`` that the package creates. The server listens on 127.0.0.1 only, with
``trust`` authentication: it is a private server for one grading run, not a course's
production database.
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

DATABASE = "gradebook"
SERVER_USER = "postgres"  # the system user of Debian's package, and the database's superuser


class GradebookServerUnavailable(RuntimeError):
    """No PostgreSQL server programs on this machine; the message names the package."""


def server_programs() -> Path:
    """The folder of ``initdb``, ``pg_ctl`` and ``postgres``."""
    found = shutil.which("pg_ctl")
    if found:
        return Path(os.path.realpath(found)).parent
    versions = sorted(Path("/usr/lib/postgresql").glob("*/bin/pg_ctl"), key=lambda p: int(p.parts[-3]))
    if versions:
        return versions[-1].parent
    raise GradebookServerUnavailable(
        "parallel grading's gradebook needs PostgreSQL: install the package 'postgresql' "
        "(e.g. sudo apt-get install postgresql), or pass --db-url of an existing server")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class PostgresServer:
    """A private PostgreSQL server with one database, ``gradebook``; ``url`` is nbgrader's ``db_url``."""

    def __init__(self, folder: Path | None = None, port: int | None = None):
        self.bin = server_programs()
        self.folder = Path(folder) if folder else Path(tempfile.mkdtemp(prefix="gradebook-postgres-"))
        self._own_folder = folder is None
        self.data = self.folder / "data"
        self.port = port or _free_port()
        self.url = f"postgresql://{SERVER_USER}@127.0.0.1:{self.port}/{DATABASE}"

    def _as_server_user(self, *command: str) -> list[str]:
        if os.geteuid() != 0:
            return list(command)
        try:
            pwd.getpwnam(SERVER_USER)
        except KeyError:
            raise GradebookServerUnavailable(
                f"PostgreSQL does not run as root, and there is no user {SERVER_USER!r} to run it as: "
                "install the package 'postgresql', which creates it") from None
        return ["runuser", "-u", SERVER_USER, "--", *command]

    def _run(self, *command: str, timeout: float = 120) -> subprocess.CompletedProcess:
        done = subprocess.run(self._as_server_user(*command), capture_output=True, text=True, timeout=timeout,
                              stdin=subprocess.DEVNULL, cwd=self.folder)
        if done.returncode != 0:
            raise RuntimeError(f"{Path(command[0]).name} failed (exit {done.returncode}): "
                               f"{(done.stderr or done.stdout).strip()[-1500:]}")
        return done

    def start(self) -> "PostgresServer":
        """Initialise the data folder (the first time), start the server, create the database."""
        self.folder.mkdir(parents=True, exist_ok=True)
        if os.geteuid() == 0:
            entry = pwd.getpwnam(SERVER_USER)
            for path in (self.folder, *(p for p in self.folder.rglob("*"))):
                os.chown(path, entry.pw_uid, entry.pw_gid)
        first_time = not (self.data / "PG_VERSION").exists()
        if first_time:
            self._run(str(self.bin / "initdb"), "-D", str(self.data), "-U", SERVER_USER, "--auth=trust",
                      "--encoding=UTF8", "--no-instructions")
        options = f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.folder} -c fsync=off"
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.folder / "server.log"),
                  "-o", options, "-w", "-t", "60", "start")
        if first_time:
            self._run(str(self.bin / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", SERVER_USER,
                      DATABASE)
        return self

    def stop(self, mode: str = "fast") -> None:
        """Stop the server (``mode`` "fast": open connections are ended; "immediate": as if it crashed)."""
        if (self.data / "postmaster.pid").exists():
            self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", mode, "-w", "-t", "60", "stop")

    def running(self) -> bool:
        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                return True
        except OSError:
            return False

    def wait_until_stopped(self, seconds: float = 30) -> None:
        deadline = time.monotonic() + seconds
        while self.running() and time.monotonic() < deadline:
            time.sleep(0.2)

    def remove(self) -> None:
        """Stop the server and delete its folder (only a folder this object made)."""
        self.stop()
        if self._own_folder:
            shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> "PostgresServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.remove()
