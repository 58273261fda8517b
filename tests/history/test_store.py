"""The SQLite store: idempotent batched writes, the reusable SQLite pieces, gap tracking and the history queries."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import msgspec
import pytest

from roomsense.agents.history.backend import open_backend
from roomsense.agents.history.errors import BackendError, BackendUnavailable, HistoryQueryError
from roomsense.agents.history.gaps import ObjectGaps
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.records import event_row, pose_row
from roomsense.agents.history.sqlite import BatchWriter, migrate, open_sqlite, sqlite_path
from roomsense.agents.history.sqlite_backend import SqliteBackend
from roomsense.protocol import codec
from roomsense.protocol.messages import ObjectLost, ObjectPlaced, Pose, ZoneEntered, ZoneLeft


def make_pose(object_id: str, seq: int, t: float, x: float = 0.0, y: float = 0.0) -> Pose:
    return Pose(
        object=object_id,
        seq=seq,
        time=t,
        x=x,
        y=y,
        heading=90.0,
        sigma_xy=2.0,
        sigma_heading=1.0,
        readers=("R1", "R2"),
        estimator="rigid",
    )


def rows_of(*messages):  # type: ignore[no-untyped-def]
    rows = []
    for message in messages:
        if isinstance(message, Pose):
            rows.append(pose_row(message, codec.encode(message), message.time + 0.01))
        elif isinstance(message, ZoneEntered | ZoneLeft | ObjectLost):
            rows.append(event_row("context", "context", message, codec.encode(message), message.time))
        else:
            rows.append(event_row("object", message.object, message, codec.encode(message), message.time))
    return rows


@pytest.fixture
def backend(tmp_path: Path):  # type: ignore[no-untyped-def]
    store = SqliteBackend(f"sqlite:///{tmp_path}/h.sqlite3")
    yield store
    store.close()


def test_sqlite_urls() -> None:
    assert sqlite_path("sqlite:///var/h.sqlite3") == "var/h.sqlite3"
    assert sqlite_path("sqlite:////tmp/h.sqlite3") == "/tmp/h.sqlite3"
    assert sqlite_path("plain/file.db") == "plain/file.db"
    with pytest.raises(BackendError, match="sqlite:///relative"):
        sqlite_path("sqlite://host/x")
    with pytest.raises(BackendError, match="unknown history database URL"):
        open_backend("mysql://x")


def test_postgres_backend_reports_what_is_missing() -> None:
    try:
        import psycopg  # noqa: F401
    except ImportError:
        with pytest.raises(BackendUnavailable, match="psycopg"):
            open_backend("postgresql://127.0.0.1:1/none")
    else:
        with pytest.raises(BackendUnavailable, match="cannot reach PostgreSQL"):
            open_backend("postgresql://127.0.0.1:1/none")


def test_open_sqlite_uses_wal_and_migrations_run_once(tmp_path: Path) -> None:
    conn = open_sqlite(tmp_path / "sub" / "x.sqlite3")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    migrations = ["CREATE TABLE a (x INTEGER)", "CREATE TABLE b (y TEXT); CREATE INDEX b_y ON b (y);"]
    assert migrate(conn, migrations) == 2
    assert migrate(conn, migrations) == 2
    assert migrate(conn, [*migrations, "ALTER TABLE a ADD COLUMN z TEXT"]) == 3
    assert [r[1] for r in conn.execute("PRAGMA table_info(a)")] == ["x", "z"]
    with pytest.raises(BackendError, match="newer than this program"):
        migrate(conn, migrations)
    with pytest.raises(BackendError, match="migration 4 failed"):
        migrate(conn, [*migrations, "ALTER TABLE a ADD COLUMN z TEXT", "CREATE TABLE broken ("])
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 3
    conn.close()


def test_inserts_are_idempotent_per_object_and_seq(backend: SqliteBackend) -> None:
    poses = [make_pose("a", seq, 100.0 + seq) for seq in range(1, 11)]
    placed = ObjectPlaced(object="a", seq=11, time=111.0, pose=poses[-1])
    assert backend.write(rows_of(*poses, placed)) == 11
    assert backend.write(rows_of(*poses[3:], placed)) == 0
    assert backend.write(rows_of(make_pose("b", 5, 100.0), *poses[:2])) == 1
    assert backend.seqs("a") == list(range(1, 12))
    assert backend.last_seqs() == {"a": 11, "b": 5}
    assert backend.counts() == {"poses": 11, "events": 1}


def test_batch_writer_flushes_by_size_and_by_time(backend: SqliteBackend) -> None:
    batches: list[int] = []

    def sink(rows: list) -> None:  # type: ignore[type-arg]
        batches.append(len(rows))
        backend.write(rows)

    writer = BatchWriter(sink, batch_rows=100, batch_ms=20.0)
    writer.submit_many(rows_of(*[make_pose("a", seq, float(seq)) for seq in range(250)]))
    assert writer.flush()
    writer.submit(rows_of(make_pose("a", 1000, 1000.0))[0])
    assert writer.flush()
    writer.close()
    assert sum(batches) == 251 and max(batches) <= 250
    assert len(backend.seqs("a")) == 251


def test_batch_writer_commits_a_lone_row_within_batch_ms(backend: SqliteBackend) -> None:
    writer = BatchWriter(backend.write, batch_rows=1000, batch_ms=10.0)
    writer.submit(rows_of(make_pose("lone", 1, 1.0))[0])
    deadline = time.monotonic() + 10.0
    while writer.written == 0 and time.monotonic() < deadline:
        time.sleep(0.005)
    writer.close()
    assert backend.seqs("lone") == [1]


def test_batch_writer_keeps_a_failed_batch_and_retries(backend: SqliteBackend) -> None:
    failures = [2]
    lock = threading.Lock()

    def flaky(rows: list) -> None:  # type: ignore[type-arg]
        with lock:
            if failures[0]:
                failures[0] -= 1
                raise sqlite3.OperationalError("database is locked")
        backend.write(rows)

    writer = BatchWriter(flaky, batch_rows=10, batch_ms=5.0)
    writer.submit_many(rows_of(*[make_pose("a", seq, float(seq)) for seq in range(30)]))
    assert writer.flush(timeout=10.0)
    writer.close()
    assert writer.failures == 2
    assert backend.seqs("a") == list(range(30))


def test_gaps_open_and_close() -> None:
    gaps = ObjectGaps()
    assert gaps.see(1) is True and gaps.fresh  # the first number seen: what came before is unknown
    assert gaps.see(2) is False
    assert gaps.see(6) is True
    assert gaps.missing == [[3, 5]]
    gaps.see(4)
    assert gaps.missing == [[3, 3], [5, 5]]
    gaps.see(3)
    gaps.see(5)
    assert gaps.missing == [] and gaps.last == 6
    gaps.see(10)
    gaps.see(20)
    assert gaps.first_missing() == 7 and gaps.missing_count() == 12
    assert gaps.give_up(12) == 5
    assert gaps.missing == [[13, 19]]


def test_trajectory_formats(backend: SqliteBackend) -> None:
    poses = [make_pose("a", seq, 1000.0 + seq, x=float(seq)) for seq in range(100)]
    backend.write(rows_of(*poses))
    queries = HistoryQueries(backend)
    rows = msgspec.json.decode(queries.answer(["objects", "a", "trajectory"], {"from": "1010", "to": "1019.5"}))
    assert rows["count"] == 10 and rows["fields"] == ["t", "x", "y", "heading", "seq"]
    assert rows["rows"][0] == [1010.0, 10.0, 0.0, 90.0, 10]
    columns = msgspec.json.decode(
        queries.answer(["objects", "a", "trajectory"], {"_time": "[1090..]", "format": "columns"})
    )
    assert columns["seq"] == list(range(90, 100)) and columns["x"][0] == 90.0
    full = msgspec.json.decode(
        queries.answer(["objects", "a", "trajectory"], {"_time": "[1000..1002]", "format": "poses"}), type=list[Pose]
    )
    assert full == poses[:3]
    default = msgspec.json.decode(queries.answer(["objects", "a", "trajectory"], {}, now=1000.0 + 3600 + 50))
    assert default["count"] == 50  # the last hour by default
    with pytest.raises(HistoryQueryError, match="format='xml'"):
        queries.answer(["objects", "a", "trajectory"], {"format": "xml"})
    with pytest.raises(HistoryQueryError, match="not a time"):
        queries.answer(["objects", "a", "trajectory"], {"from": "soon"})


def test_where_at_and_events(backend: SqliteBackend) -> None:
    poses = [make_pose("a", seq, 1000.0 + 10 * seq, x=float(seq)) for seq in range(5)]
    placed = ObjectPlaced(object="a", seq=5, time=1045.0, pose=poses[-1])
    backend.write(rows_of(*poses, placed))
    queries = HistoryQueries(backend)
    at = msgspec.json.decode(queries.answer(["objects", "a", "at"], {"t": "1025"}))
    assert at["pose"]["seq"] == 2 and at["t"] == 1025.0
    assert msgspec.json.decode(queries.answer(["objects", "a", "at"], {"t": "10"}))["pose"] is None
    events = msgspec.json.decode(queries.answer(["objects", "a", "events"], {"_time": "[1040..1050]"}))
    assert [e["type"] for e in events] == ["object-placed"]
    assert msgspec.json.decode(queries.answer(["objects", "a", "events"], {"type": "zone-entered"})) == []
    with pytest.raises(HistoryQueryError, match="needs t="):
        queries.answer(["objects", "a", "at"], {})
    with pytest.raises(HistoryQueryError, match="unknown history key 'nope'"):
        queries.answer(["nope"], {})


def test_zone_visits_and_time_per_zone(backend: SqliteBackend) -> None:
    backend.write(
        rows_of(
            ZoneEntered(object="a", seq=1, time=100.0, zone="stage"),
            ZoneEntered(object="b", seq=2, time=110.0, zone="stage"),
            ZoneLeft(object="a", seq=3, time=130.0, zone="stage"),
            ZoneEntered(object="a", seq=4, time=130.0, zone="audience"),
            ObjectLost(object="b", seq=5, time=150.0),
            ZoneEntered(object="a", seq=6, time=200.0, zone="stage"),
            ZoneEntered(object="c", seq=7, time=300.0, zone="stage"),
        )
    )
    queries = HistoryQueries(backend)
    visitors = msgspec.json.decode(queries.answer(["zones", "stage", "objects"], {"from": "120", "to": "250"}, now=1e9))
    assert sorted(visitors["objects"]) == ["a", "b"]
    assert visitors["objects"]["a"]["intervals"] == [[120.0, 130.0], [200.0, 250.0]]
    assert visitors["objects"]["b"]["seconds"] == pytest.approx(30.0)
    spent = msgspec.json.decode(queries.answer(["objects", "a", "zones"], {"from": "0", "to": "230"}, now=1e9))
    assert spent["zones"]["stage"]["seconds"] == pytest.approx(60.0)
    assert spent["zones"]["audience"]["seconds"] == pytest.approx(100.0)
    still_open = msgspec.json.decode(queries.answer(["objects", "c", "zones"], {"from": "0"}, now=310.0))
    assert still_open["zones"]["stage"]["seconds"] == pytest.approx(10.0)


def test_objects_and_stats(backend: SqliteBackend) -> None:
    backend.write(rows_of(make_pose("a", 1, 10.0), make_pose("a", 2, 20.0), make_pose("b", 7, 15.0)))
    queries = HistoryQueries(backend, stats=lambda: {"garbage": {}})
    assert msgspec.json.decode(queries.answer(["objects"], {})) == [
        {"object": "a", "poses": 2, "first": 10.0, "last": 20.0, "last_seq": 2},
        {"object": "b", "poses": 1, "first": 15.0, "last": 15.0, "last_seq": 7},
    ]
    assert msgspec.json.decode(queries.answer(["stats"], {})) == {"poses": 3, "events": 0, "garbage": {}}
