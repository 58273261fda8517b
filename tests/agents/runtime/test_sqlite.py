"""The SQLite pieces every store uses: URLs, WAL connections, migrations (also when several open at once)."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from roomsense.agents.runtime import DatabaseError
from roomsense.agents.runtime.sqlite import migrate, open_sqlite, sqlite_path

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
