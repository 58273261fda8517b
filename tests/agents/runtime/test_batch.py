"""The batch writer: commits by size and by time, keeps a failed batch and retries it (a real SQLite sink).

A full disk is SQLite's own: ``PRAGMA max_page_count`` makes it answer SQLITE_FULL exactly as a full disk does.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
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


class BlobTable:
    """A table of numbered 1000-byte blobs whose database can be made full (SQLite's ``max_page_count``)."""

    def __init__(self, path: Path) -> None:
        self.conn = open_sqlite(path)
        migrate(self.conn, ["CREATE TABLE blobs (n INTEGER PRIMARY KEY, data BLOB NOT NULL)"])

    def write(self, rows: list[int]) -> None:
        conn = self.conn
        try:
            conn.execute("BEGIN")
            conn.executemany("INSERT INTO blobs VALUES (?, ?)", [(n, bytes(1000)) for n in rows])
            conn.execute("COMMIT")
        except BaseException:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise

    def fill_up(self) -> None:
        """SQLite answers SQLITE_FULL, as on a full disk, as soon as the file would grow."""
        pages = self.conn.execute("PRAGMA page_count").fetchone()[0]
        self.conn.execute(f"PRAGMA max_page_count = {pages}")

    def free_up(self) -> None:
        self.conn.execute("PRAGMA max_page_count = 1073741823")

    def numbers(self) -> list[int]:
        return [n for (n,) in self.conn.execute("SELECT n FROM blobs ORDER BY n")]


@pytest.fixture
def blobs(tmp_path: Path) -> Iterator[BlobTable]:
    made = BlobTable(tmp_path / "blobs.sqlite3")
    yield made
    made.conn.close()


def wait_until(condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def test_pending_counts_every_item_not_written_while_the_sink_fails(blobs: BlobTable) -> None:
    blobs.fill_up()
    writer: BatchWriter[int] = BatchWriter(blobs.write, batch_rows=100, batch_ms=5.0, retry_max_s=0.05)
    writer.submit_many(list(range(2000)))
    assert wait_until(lambda: writer.failures >= 2)
    # The batch in hand and its retries count: nothing waits unseen.
    assert writer.pending == 2000 and writer.written == 0 and writer.failing
    assert isinstance(writer.last_error, sqlite3.OperationalError) and "full" in str(writer.last_error)
    assert writer.oldest() == 0
    blobs.free_up()
    assert writer.flush(timeout=10.0)
    assert writer.pending == 0 and not writer.failing and writer.last_error is None
    writer.close()
    assert blobs.numbers() == list(range(2000))


def test_a_full_spool_drops_the_newest_and_hands_them_over(blobs: BlobTable) -> None:
    dropped: list[int] = []
    writer: BatchWriter[int] = BatchWriter(
        blobs.write, batch_rows=10, batch_ms=5.0, spool_items=50, on_drop=dropped.extend, retry_max_s=0.05
    )
    writer.submit_many(list(range(20)))
    assert writer.flush()
    blobs.fill_up()
    writer.submit_many(list(range(20, 40)))
    assert wait_until(lambda: writer.failing)
    for n in range(40, 100):
        writer.submit(n)
    # 50 wait (the oldest ones: what the spool took first), the 30 newest were handed over, none silently
    assert writer.pending == 50 and writer.dropped == 30 and dropped == list(range(70, 100))
    assert writer.oldest() == 20
    blobs.free_up()
    assert writer.flush(timeout=10.0)
    writer.close()
    assert blobs.numbers() == list(range(70)) and writer.written == 70


def test_a_spool_of_zero_keeps_nothing_while_the_sink_fails(blobs: BlobTable) -> None:
    dropped: list[int] = []
    writer: BatchWriter[int] = BatchWriter(
        blobs.write, batch_rows=10, batch_ms=5.0, spool_items=0, on_drop=dropped.extend, retry_max_s=0.05
    )
    blobs.fill_up()
    writer.submit_many(list(range(10)))
    assert wait_until(lambda: writer.failing and writer.pending == 0)
    assert dropped == list(range(10)) and writer.dropped == 10
    writer.close()


def test_close_says_what_it_could_not_write(blobs: BlobTable, caplog: pytest.LogCaptureFixture) -> None:
    blobs.fill_up()
    writer: BatchWriter[int] = BatchWriter(blobs.write, batch_rows=10, batch_ms=5.0, retry_max_s=0.05, name="blobs")
    writer.submit_many(list(range(25)))
    assert wait_until(lambda: writer.failing)
    with caplog.at_level(logging.ERROR, logger="roomsense.agents.runtime.batch"):
        unwritten = writer.close(timeout=0.5)
    assert unwritten == list(range(25)) and writer.unwritten == unwritten
    said = [r.getMessage() for r in caplog.records if "before close" in r.getMessage()]
    assert said == [
        "blobs: 25 items could not be written before close (0 written, 0 dropped while the spool was full;"
        " the sink's last error: database or disk is full)"
    ]
    assert blobs.numbers() == []


def test_close_writes_what_a_recovered_sink_takes_in_time(blobs: BlobTable) -> None:
    blobs.fill_up()
    writer: BatchWriter[int] = BatchWriter(blobs.write, batch_rows=10, batch_ms=5.0, retry_max_s=0.05)
    writer.submit_many(list(range(25)))
    assert wait_until(lambda: writer.failing)
    blobs.free_up()
    assert writer.close(timeout=10.0) == []
    assert blobs.numbers() == list(range(25))
