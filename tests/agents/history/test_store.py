"""The SQLite backend and the queries over it: URLs, idempotent writes, gap tracking, every history key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from roomsense.agents.history.backends import open_backend
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.history.errors import BackendError, BackendUnavailable, HistoryQueryError
from roomsense.agents.history.gaps import ObjectGaps
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.records import event_row, pose_row
from roomsense.agents.runtime import DatabaseError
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


def test_database_urls(tmp_path: Path) -> None:
    with pytest.raises(BackendError, match="unknown history database URL"):
        open_backend("mysql://x")
    with pytest.raises(DatabaseError, match="sqlite:///relative"):
        open_backend("sqlite://host/x")
    with pytest.raises(BackendError, match="needs a file database"):
        open_backend("sqlite:///:memory:")
    assert issubclass(BackendError, DatabaseError)
    backend = open_backend(str(tmp_path / "plain.sqlite3"))
    assert isinstance(backend, SqliteBackend) and backend.redacted_url == str(tmp_path / "plain.sqlite3")
    backend.close()


def test_open_backend_imports_only_the_chosen_backend(tmp_path: Path) -> None:
    script = (
        "import sys\n"
        "from roomsense.agents.history.backends import open_backend\n"
        f"open_backend('sqlite:///{tmp_path}/h.sqlite3').close()\n"
        "print(sorted(m for m in sys.modules if m.startswith(('roomsense.agents.history.backends', 'psycopg'))))\n"
    )
    loaded = subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True).stdout
    assert loaded.split() == [
        "['roomsense.agents.history.backends',",
        "'roomsense.agents.history.backends.base',",
        "'roomsense.agents.history.backends.sqlite']",
    ]


def test_postgres_backend_reports_what_is_missing() -> None:
    try:
        import psycopg  # noqa: F401
    except ImportError:
        with pytest.raises(BackendUnavailable, match="psycopg"):
            open_backend("postgresql://127.0.0.1:1/none")
    else:
        with pytest.raises(BackendUnavailable, match="cannot reach PostgreSQL"):
            open_backend("postgresql://127.0.0.1:1/none")


def test_inserts_are_idempotent_per_object_and_seq(sqlite_backend: SqliteBackend) -> None:
    poses = [make_pose("a", seq, 100.0 + seq) for seq in range(1, 11)]
    placed = ObjectPlaced(object="a", seq=11, time=111.0, pose=poses[-1])
    assert sqlite_backend.write(rows_of(*poses, placed)) == (11, 0, 0)
    assert sqlite_backend.write(rows_of(*poses[3:], placed)) == (0, 8, 0)
    assert sqlite_backend.write(rows_of(make_pose("b", 5, 100.0), *poses[:2])) == (1, 2, 0)
    assert sqlite_backend.seqs("a") == list(range(1, 12))
    assert sqlite_backend.last_seqs() == {"a": 11, "b": 5}
    assert sqlite_backend.counts() == {"poses": 11, "events": 1, "quarantine": 0}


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


def test_trajectory_formats(sqlite_backend: SqliteBackend) -> None:
    poses = [make_pose("a", seq, 1000.0 + seq, x=float(seq)) for seq in range(100)]
    sqlite_backend.write(rows_of(*poses))
    queries = HistoryQueries(sqlite_backend)
    rows = msgspec.json.decode(queries.answer(["objects", "a", "trajectory"], {"from": "1010", "to": "1019.5"}))
    assert rows["count"] == 10 and rows["fields"] == ["t", "x", "y", "heading", "seq", "room"]
    assert rows["rows"][0] == [1010.0, 10.0, 0.0, 90.0, 10, ""]  # rows stored without their room: ""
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


def test_where_at_and_events(sqlite_backend: SqliteBackend) -> None:
    poses = [make_pose("a", seq, 1000.0 + 10 * seq, x=float(seq)) for seq in range(5)]
    placed = ObjectPlaced(object="a", seq=5, time=1045.0, pose=poses[-1])
    sqlite_backend.write(rows_of(*poses, placed))
    queries = HistoryQueries(sqlite_backend)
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


def test_zone_visits_and_time_per_zone(sqlite_backend: SqliteBackend) -> None:
    sqlite_backend.write(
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
    queries = HistoryQueries(sqlite_backend)
    visitors = msgspec.json.decode(queries.answer(["zones", "stage", "objects"], {"from": "120", "to": "250"}, now=1e9))
    assert sorted(visitors["objects"]) == ["a", "b"]
    assert visitors["objects"]["a"]["intervals"] == [[120.0, 130.0], [200.0, 250.0]]
    assert visitors["objects"]["b"]["seconds"] == pytest.approx(30.0)
    spent = msgspec.json.decode(queries.answer(["objects", "a", "zones"], {"from": "0", "to": "230"}, now=1e9))
    assert spent["zones"]["stage"]["seconds"] == pytest.approx(60.0)
    assert spent["zones"]["audience"]["seconds"] == pytest.approx(100.0)
    still_open = msgspec.json.decode(queries.answer(["objects", "c", "zones"], {"from": "0"}, now=310.0))
    assert still_open["zones"]["stage"]["seconds"] == pytest.approx(10.0)


def test_objects_and_stats(sqlite_backend: SqliteBackend) -> None:
    sqlite_backend.write(rows_of(make_pose("a", 1, 10.0), make_pose("a", 2, 20.0), make_pose("b", 7, 15.0)))
    queries = HistoryQueries(sqlite_backend, stats=lambda: {"garbage": {}})
    assert msgspec.json.decode(queries.answer(["objects"], {})) == [
        {"object": "a", "poses": 2, "first": 10.0, "last": 20.0, "last_seq": 2},
        {"object": "b", "poses": 1, "first": 15.0, "last": 15.0, "last_seq": 7},
    ]
    assert msgspec.json.decode(queries.answer(["stats"], {})) == {
        "poses": 3,
        "events": 0,
        "quarantine": 0,
        "garbage": {},
    }
