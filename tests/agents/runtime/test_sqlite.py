"""The SQLite pieces every store uses: URLs, WAL connections, migrations (also when several open at once),
the file's identity and writability, and storage errors told from a row's."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import threading
from pathlib import Path

import pytest

from roomsense.agents.runtime import DatabaseError
from roomsense.agents.runtime.sqlite import (
    FileIdentity,
    file_problem,
    is_storage_error,
    migrate,
    open_sqlite,
    sqlite_path,
)

MIGRATIONS = (
    "CREATE TABLE students (id TEXT PRIMARY KEY, name TEXT NOT NULL);",
    "CREATE TABLE tags (uid TEXT PRIMARY KEY, student TEXT NOT NULL REFERENCES students(id));",
)


def test_sqlite_urls() -> None:
    assert sqlite_path("sqlite:///var/h.sqlite3") == "var/h.sqlite3"
    assert sqlite_path("sqlite:////tmp/h.sqlite3") == "/tmp/h.sqlite3"
    assert sqlite_path("plain/file.db") == "plain/file.db"
    with pytest.raises(DatabaseError, match="sqlite:///relative"):
        sqlite_path("sqlite://host/x")


def test_open_sqlite_uses_wal_and_migrations_run_once(tmp_path: Path) -> None:
    conn = open_sqlite(tmp_path / "sub" / "x.sqlite3")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    migrations = ["CREATE TABLE a (x INTEGER)", "CREATE TABLE b (y TEXT); CREATE INDEX b_y ON b (y);"]
    assert migrate(conn, migrations) == 2
    assert migrate(conn, migrations) == 2
    assert migrate(conn, [*migrations, "ALTER TABLE a ADD COLUMN z TEXT"]) == 3
    assert [r[1] for r in conn.execute("PRAGMA table_info(a)")] == ["x", "z"]
    with pytest.raises(DatabaseError, match="newer than this program"):
        migrate(conn, migrations)
    with pytest.raises(DatabaseError, match="migration 4 failed"):
        migrate(conn, [*migrations, "ALTER TABLE a ADD COLUMN z TEXT", "CREATE TABLE broken ("])
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 3
    conn.close()


def test_concurrent_migrations_apply_each_step_once(tmp_path: Path) -> None:
    path = tmp_path / "shared.sqlite3"
    start = threading.Barrier(8)
    versions: list[int] = []
    failures: list[BaseException] = []

    def open_and_migrate() -> None:
        conn = open_sqlite(path)
        try:
            start.wait()
            versions.append(migrate(conn, MIGRATIONS))
        except BaseException as exc:  # collected and asserted below
            failures.append(exc)
        finally:
            conn.close()

    threads = [threading.Thread(target=open_and_migrate) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()

    assert failures == []
    assert versions == [2] * 8
    conn = open_sqlite(path)
    tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"students", "tags"} <= tables
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 2
    conn.close()


def test_a_file_deleted_or_replaced_under_an_open_connection_is_told(tmp_path: Path) -> None:
    path = tmp_path / "store.sqlite3"
    conn = open_sqlite(path)
    migrate(conn, MIGRATIONS)
    identity = FileIdentity.of(path)
    assert file_problem(path, identity) is None
    path.unlink()
    conn.execute("INSERT INTO students VALUES ('s1', 'Ada')")  # SQLite goes on, into the unlinked file
    assert file_problem(path, identity) == ("deleted", f"the database file {path} was deleted")
    other = open_sqlite(tmp_path / "other.sqlite3")
    other.close()
    os.replace(tmp_path / "other.sqlite3", path)
    assert file_problem(path, identity) == ("replaced", f"the database file {path} was replaced by another file")
    conn.close()


def read_only(path: Path, on: bool) -> None:
    """Make ``path`` unwritable for this process, or writable again: immutable for root (whom no mode stops)."""
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i" if on else "-i", str(path)], check=True)
    else:
        path.chmod((0o555 if path.is_dir() else 0o444) if on else (0o755 if path.is_dir() else 0o644))


def test_a_file_that_is_no_longer_writable_is_told(tmp_path: Path) -> None:
    path = tmp_path / "store.sqlite3"
    open_sqlite(path).close()
    identity = FileIdentity.of(path)
    read_only(path, True)
    try:
        assert file_problem(path, identity) == ("unwritable", f"the database file {path} is not writable any more")
    finally:
        read_only(path, False)
    assert file_problem(path, identity) is None
    read_only(tmp_path, True)
    try:
        assert file_problem(path, identity) == (
            "unwritable",
            f"the database's folder {tmp_path} is not writable any more",
        )
    finally:
        read_only(tmp_path, False)


def test_storage_errors_are_told_from_a_row_the_database_refuses(tmp_path: Path) -> None:
    conn = open_sqlite(tmp_path / "errors.sqlite3")
    migrate(conn, ["CREATE TABLE t (n INTEGER NOT NULL, data BLOB NOT NULL)"])

    def raised(sql: str, params: tuple[object, ...] = ()) -> BaseException:
        try:
            conn.execute(sql, params)
        except Exception as exc:
            return exc
        raise AssertionError(f"{sql} {params!r} did not fail")

    # a row's fault: the next row may well go in
    assert not is_storage_error(raised("INSERT INTO t VALUES (?, ?)", (2**63, b"")))  # OverflowError
    assert not is_storage_error(raised("INSERT INTO t VALUES (?, ?)", (None, b"")))  # NOT NULL
    assert not is_storage_error(raised("INSERT INTO t VALUES (?, ?)", ("\ud800", b"")))  # not UTF-8
    assert not is_storage_error(raised("INSERT INTO t VALUES (?, ?)", (1,)))  # bindings
    conn.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, 100)
    assert not is_storage_error(raised("INSERT INTO t VALUES (?, ?)", (1, bytes(1000))))  # SQLITE_TOOBIG
    conn.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, 1_000_000)
    # the database's trouble: no row would go in
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    conn.execute(f"PRAGMA max_page_count = {pages}")
    full = raised("INSERT INTO t VALUES (?, ?)", (1, bytes(100_000)))
    assert getattr(full, "sqlite_errorname", None) == "SQLITE_FULL" and is_storage_error(full)
    conn.close()
    assert is_storage_error(raised("SELECT 1"))  # a closed connection
    readonly = open_sqlite(tmp_path / "errors.sqlite3", readonly=True)
    failed = None
    try:
        readonly.execute("INSERT INTO t VALUES (1, x'00')")
    except sqlite3.Error as exc:
        failed = exc
    readonly.close()
    assert failed is not None and is_storage_error(failed)
