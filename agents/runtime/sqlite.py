"""Reusable SQLite pieces: a tuned WAL connection, a migration runner, and what a store watches for.

Every store of the project (the history store, the floor's student registry) uses them::

    conn = open_sqlite("var/registry.sqlite3")
    migrate(conn, ["CREATE TABLE students (tag TEXT PRIMARY KEY, name TEXT)", "ALTER TABLE …"])

A store that runs for weeks also checks that its file is still the one it opened
(:class:`FileIdentity`, :func:`file_problem`: deleted, replaced, no longer writable)
and tells a failure of the database (full, read-only, I/O) from a row the database
refuses (:func:`is_storage_error`), so one bad row never stops it.

Durability: WAL with ``synchronous=NORMAL`` loses nothing that was committed
when the *process* dies (``kill -9``); only an operating-system crash or power
loss can drop the last commits. Pass ``synchronous="FULL"`` to cover those too.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from .errors import DatabaseError


def sqlite_path(url: str) -> str:
    """``sqlite:///var/x.sqlite3`` → ``var/x.sqlite3``; ``sqlite:////abs/x`` → ``/abs/x``; a plain path stays."""
    if url.startswith("sqlite://"):
        rest = url[len("sqlite://") :]
        if not rest.startswith("/"):
            raise DatabaseError(f"{url!r}: a SQLite URL is sqlite:///relative/path or sqlite:////absolute/path")
        return rest[1:] or ":memory:"
    return url


def open_sqlite(path: str | Path, *, synchronous: str = "NORMAL", readonly: bool = False) -> sqlite3.Connection:
    """A connection in WAL mode with a busy timeout, usable from any one thread at a time."""
    target = str(path)
    try:
        if target != ":memory:" and not readonly:
            Path(target).parent.mkdir(parents=True, exist_ok=True)
        if readonly:
            conn = sqlite3.connect(f"file:{target}?mode=ro", uri=True, check_same_thread=False, timeout=10.0)
        else:
            conn = sqlite3.connect(target, check_same_thread=False, timeout=10.0, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute(f"PRAGMA synchronous={synchronous}")
        conn.execute("PRAGMA busy_timeout=10000")
        conn.execute("PRAGMA temp_store=MEMORY")
        conn.execute("PRAGMA cache_size=-65536")
        conn.execute("PRAGMA mmap_size=268435456")
        conn.execute("PRAGMA foreign_keys=ON")
    except (sqlite3.Error, OSError) as exc:
        raise DatabaseError(f"cannot open SQLite database {target}: {exc}") from exc
    return conn


def migrate(conn: sqlite3.Connection, migrations: Sequence[str]) -> int:
    """Apply the migrations not applied yet (tracked in ``PRAGMA user_version``); returns the new version.

    Migration ``i`` (0-based) brings the schema to version ``i + 1``; each runs
    in its own transaction together with the version bump. Never edit an
    applied migration: append a new one.
    """
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > len(migrations):
        raise DatabaseError(f"database schema version {version} is newer than this program knows ({len(migrations)})")
    for index in range(version, len(migrations)):
        try:
            conn.execute("BEGIN IMMEDIATE")
            # Another process may have migrated while this one waited for the write lock.
            if conn.execute("PRAGMA user_version").fetchone()[0] > index:
                conn.execute("COMMIT")
                continue
            for statement in _statements(migrations[index]):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version={index + 1}")
            conn.execute("COMMIT")
        except sqlite3.Error as exc:
            conn.execute("ROLLBACK")
            raise DatabaseError(f"migration {index + 1} failed: {exc}") from exc
    return len(migrations)


def _statements(script: str) -> list[str]:
    """Split a script into complete statements (a ``;`` inside a string or trigger body does not split)."""
    statements: list[str] = []
    current = ""
    for char in script:
        current += char
        if char == ";" and sqlite3.complete_statement(current):
            statements.append(current.strip())
            current = ""
    if current.strip():
        statements.append(current.strip())
    return statements


# ---------------------------------------------------------------- what a long-running store watches


@dataclass(frozen=True, slots=True)
class FileIdentity:
    """Which file a path named when a store opened it: its device and inode."""

    device: int
    inode: int

    @classmethod
    def of(cls, path: str | Path) -> FileIdentity:
        """The identity of the file at ``path`` now (``OSError`` when there is none)."""
        status = os.stat(path)
        return cls(status.st_dev, status.st_ino)


class FileProblem(NamedTuple):
    """What is wrong with a database file: ``kind`` is ``deleted``, ``replaced`` or ``unwritable``."""

    kind: str
    text: str


def file_problem(path: str | Path, identity: FileIdentity) -> FileProblem | None:
    """What is wrong with the database at ``path`` that was ``identity`` when it was opened; ``None`` when nothing.

    *deleted*: no file at ``path`` any more (a connection still open writes into the unlinked file,
    which is gone when it closes); *replaced*: another file (another inode) at ``path``; *unwritable*:
    the file or its folder no longer grants this process write access (writes through the open
    connection may still succeed, a reopen would not).
    """
    try:
        status = os.stat(path)
    except FileNotFoundError:
        return FileProblem("deleted", f"the database file {path} was deleted")
    except OSError as exc:
        return FileProblem("unwritable", f"the database file {path} cannot be examined: {exc}")
    if (status.st_dev, status.st_ino) != (identity.device, identity.inode):
        return FileProblem("replaced", f"the database file {path} was replaced by another file")
    if not os.access(path, os.W_OK):
        return FileProblem("unwritable", f"the database file {path} is not writable any more")
    folder = Path(path).parent
    if not os.access(folder, os.W_OK):
        return FileProblem("unwritable", f"the database's folder {folder} is not writable any more")
    return None


_STORAGE_CODES = frozenset(
    {
        "SQLITE_ERROR",
        "SQLITE_INTERNAL",
        "SQLITE_PERM",
        "SQLITE_ABORT",
        "SQLITE_BUSY",
        "SQLITE_LOCKED",
        "SQLITE_NOMEM",
        "SQLITE_READONLY",
        "SQLITE_INTERRUPT",
        "SQLITE_IOERR",
        "SQLITE_CORRUPT",
        "SQLITE_FULL",
        "SQLITE_CANTOPEN",
        "SQLITE_PROTOCOL",
        "SQLITE_SCHEMA",
        "SQLITE_NOLFS",
        "SQLITE_AUTH",
        "SQLITE_NOTADB",
    }
)
"""Primary result codes that are the database's trouble whatever the rows (``SQLITE_TOOBIG``, constraints: a row's)."""


def is_storage_error(exc: BaseException) -> bool:
    """True when ``exc`` says the database cannot take writes (full, read-only, I/O, locked, gone).

    False when it is one row's fault: a value SQLite cannot bind (``OverflowError`` for an integer
    beyond 64 bits, an unsupported type, a string that is not UTF-8), a constraint, a blob too big.
    """
    if isinstance(exc, MemoryError | OSError):
        return True
    if not isinstance(exc, sqlite3.Error):
        return False
    name = getattr(exc, "sqlite_errorname", None) or ""
    primary = "_".join(name.split("_")[:2])
    if primary in _STORAGE_CODES:
        return True
    if primary:
        return False
    if isinstance(exc, sqlite3.IntegrityError | sqlite3.DataError | sqlite3.InterfaceError):
        return False
    if isinstance(exc, sqlite3.ProgrammingError):
        return "closed" in str(exc)  # a closed connection; otherwise a binding the row made impossible
    return True  # an OperationalError or DatabaseError without a code: the connection's state
