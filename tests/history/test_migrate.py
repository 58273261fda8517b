"""Schema migrations are safe when several processes open the same database at once."""

from __future__ import annotations

import threading
from pathlib import Path

from roomsense.agents.history.sqlite import migrate, open_sqlite

MIGRATIONS = (
    "CREATE TABLE students (id TEXT PRIMARY KEY, name TEXT NOT NULL);",
    "CREATE TABLE tags (uid TEXT PRIMARY KEY, student TEXT NOT NULL REFERENCES students(id));",
)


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
