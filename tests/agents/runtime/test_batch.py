"""The batch writer: commits by size and by time, keeps a failed batch and retries it (a real SQLite sink)."""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from roomsense.agents.runtime import BatchWriter
from roomsense.agents.runtime.sqlite import migrate, open_sqlite


class Table:
    """One SQLite table of numbers; ``write`` commits a batch in one transaction."""

    def __init__(self, path: Path) -> None:
        self.conn = open_sqlite(path)
        migrate(self.conn, ["CREATE TABLE numbers (n INTEGER PRIMARY KEY)"])

    def write(self, rows: list[tuple[int]]) -> None:
        with self.conn:
            self.conn.execute("BEGIN")
            self.conn.executemany("INSERT INTO numbers VALUES (?)", rows)

    def numbers(self) -> list[int]:
        return [n for (n,) in self.conn.execute("SELECT n FROM numbers ORDER BY n")]


@pytest.fixture
def table(tmp_path: Path) -> Iterator[Table]:
    made = Table(tmp_path / "batch.sqlite3")
    yield made
    made.conn.close()


def test_batch_writer_flushes_by_size_and_by_time(table: Table) -> None:
    batches: list[int] = []

    def sink(rows: list[tuple[int]]) -> None:
        batches.append(len(rows))
        table.write(rows)

    writer = BatchWriter(sink, batch_rows=100, batch_ms=20.0)
    writer.submit_many([(n,) for n in range(250)])
    assert writer.flush()
    writer.submit((1000,))
    assert writer.flush()
    writer.close()
    assert sum(batches) == 251 and max(batches) <= 250
    assert len(table.numbers()) == 251 and writer.written == 251


def test_batch_writer_commits_a_lone_row_within_batch_ms(table: Table) -> None:
    writer = BatchWriter(table.write, batch_rows=1000, batch_ms=10.0)
    writer.submit((1,))
    deadline = time.monotonic() + 10.0
    while writer.written == 0 and time.monotonic() < deadline:
        time.sleep(0.005)
    writer.close()
    assert table.numbers() == [1]


def test_a_full_batch_is_committed_on_the_calling_thread(table: Table) -> None:
    threads: list[str] = []

    def sink(rows: list[tuple[int]]) -> None:
        threads.append(threading.current_thread().name)
        table.write(rows)

    writer = BatchWriter(sink, batch_rows=10, batch_ms=10_000.0, name="writer")
    writer.submit_many([(n,) for n in range(10)], write_full=True)
    assert threads == [threading.current_thread().name] and writer.written == 10
    writer.close()
    assert table.numbers() == list(range(10))


def test_batch_writer_keeps_a_failed_batch_and_retries(table: Table) -> None:
    failures = [2]
    lock = threading.Lock()

    def flaky(rows: list[tuple[int]]) -> None:
        with lock:
            if failures[0]:
                failures[0] -= 1
                raise sqlite3.OperationalError("database is locked")
        table.write(rows)

    writer = BatchWriter(flaky, batch_rows=10, batch_ms=5.0)
    writer.submit_many([(n,) for n in range(30)])
    assert writer.flush(timeout=10.0)
    writer.close()
    assert writer.failures == 2
    assert table.numbers() == list(range(30))
