"""Reusable SQLite pieces: a tuned WAL connection and a migration runner.

Every store of the project (the history store, the floor's student registry) uses them::

    conn = open_sqlite("var/registry.sqlite3")
    migrate(conn, ["CREATE TABLE students (tag TEXT PRIMARY KEY, name TEXT)", "ALTER TABLE …"])

Durability: WAL with ``synchronous=NORMAL`` loses nothing that was committed
when the *process* dies (``kill -9``); only an operating-system crash or power
loss can drop the last commits. Pass ``synchronous="FULL"`` to cover those too.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from pathlib import Path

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
