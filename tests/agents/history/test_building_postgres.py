"""A building's history in one PostgreSQL database (``ROOMSENSE_POSTGRES_URL``), in a throw-away schema.

Skipped, with the reason, when psycopg is not installed or no server is reachable. The building's
store runs as ``roomsense agent history --room building`` does, a room's own store beside it into the
same database; the schema of an older roomsense is migrated with its rows kept.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from roomsense.agents.history.backends.postgres import MIGRATIONS, PostgresBackend
from roomsense.agents.history.errors import BackendUnavailable
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.scope import HistoryScope, history_scope

from ...support.processes import start_logged, terminate_all
from ...support.waiting import wait_for
from .building import House, ask, building_text, house, sees, start_store, stored_seqs

psycopg = pytest.importorskip("psycopg", reason="psycopg is not installed (pip install 'roomsense[postgres]')")
pytestmark = pytest.mark.postgres

URL = os.environ.get("ROOMSENSE_POSTGRES_URL", "postgresql://postgres@127.0.0.1:5432/postgres")


@pytest.fixture
def database() -> Iterator[str]:
    """The URL of a fresh schema of the server (dropped at the end)."""
    schema = f"roomsense_test_{uuid.uuid4().hex[:12]}"
    try:
        with psycopg.connect(URL, autocommit=True, connect_timeout=3) as admin:
            admin.execute(f"CREATE SCHEMA {schema}")
    except psycopg.OperationalError as exc:
        pytest.skip(f"no PostgreSQL server reachable at {URL} (set ROOMSENSE_POSTGRES_URL): {exc}")
    separator = "&" if "?" in URL else "?"
    yield f"{URL}{separator}options=-csearch_path%3D{schema}"
    with psycopg.connect(URL, autocommit=True) as admin:
        admin.execute(f"DROP SCHEMA {schema} CASCADE")


def backend(url: str) -> PostgresBackend:
    try:
        return PostgresBackend(url)
    except BackendUnavailable as exc:
        pytest.skip(str(exc))


@pytest.fixture
def split_home(tmp_path: Path, database: str) -> Iterator[House]:
    """The building with its history in the database, and west's own store writing into the same one."""
    yield from house(tmp_path, building_text(database, own={"west": database}))


def test_the_buildings_store_and_a_rooms_own_store_share_one_database(split_home: House, database: str) -> None:
    h = split_home
    building_scope, west_scope = history_scope(h.folder, "building"), HistoryScope.own_room(h.building, "west")
    assert building_scope.view.history.db == database == west_scope.view.history.db
    whole, west_db = backend(database), backend(database)  # two stores migrate one schema at the same time
    building_store, west_store = start_store(h, building_scope, whole), start_store(h, west_scope, west_db)
    try:
        app = h.session("west")
        sees(app, "lab/building/agents/history/main")
        sees(app, "lab/west/agents/history/main")
        walker = h.walker("cart", "east")
        for store in (building_store, west_store):
            wait_for(lambda s=store: s.ingest.admission.sources.alive("cart"), 20.0, "cart's token")  # type: ignore[misc]
        east = [walker.pose(10.0 + i, 10.0).seq for i in range(4)]
        walker.hand_over("west")
        west = [walker.pose(50.0 + i, 10.0).seq for i in range(4)]
        everything = [*east, east[-1] + 1, east[-1] + 2, *west]
        wait_for(lambda: stored_seqs(whole, "cart") == everything, 20.0, "both stores' rows in the one database")

        # The building's answer reads the whole database: one trajectory over both stores' rows.
        answered = ask(app, "lab/*/history/objects/cart/trajectory")
        assert sorted(answered) == [
            f"lab/{room}/history/objects/cart/trajectory" for room in ("building", "east", "hall", "west")
        ]
        rows = answered["lab/building/history/objects/cart/trajectory"]["rows"]
        assert [(row[4], row[5]) for row in rows] == [(s, "east") for s in east] + [(s, "west") for s in west]
        assert [row[4] for row in answered["lab/west/history/objects/cart/trajectory"]["rows"]] == west
        assert [row[4] for row in answered["lab/east/history/objects/cart/trajectory"]["rows"]] == east
        at = ask(app, "lab/building/history/objects/cart/at?t=now()")["lab/building/history/objects/cart/at"]
        assert at["room"] == "west" and at["pose"]["seq"] == west[-1]
        assert building_store.lost == 0 and west_store.lost == 0
        walker.close()
    finally:
        west_store.close()
        building_store.close()
        whole.close()
        west_db.close()


@pytest.fixture
def pg_home(tmp_path: Path, database: str) -> Iterator[House]:
    """The building with its one history in the database."""
    yield from house(tmp_path, building_text(database))


def test_roomsense_agent_history_room_building_stores_every_room_into_postgresql(
    pg_home: House, tmp_path: Path, database: str
) -> None:
    h = pg_home
    log = tmp_path / "history.log"
    process = start_logged(log, "agent", "history", "-d", str(h.folder), "--room", "building")
    try:
        app = h.session("hall")
        sees(app, "lab/building/agents/history/main", timeout=60.0)
        walkers = {room: h.walker(f"obj-{room}", room) for room in ("east", "west", "hall")}
        for walker in walkers.values():
            sees(app, f"lab/{walker.room}/agents/object/{walker.object_id}")
        published = {room: [w.pose(20.0, 20.0 + i).seq for i in range(3)] for room, w in walkers.items()}

        def stored() -> bool:
            objects = ask(app, "lab/building/history/objects").get("lab/building/history/objects", [])
            return {o["object"]: o["poses"] for o in objects} == {f"obj-{room}": 3 for room in published}

        wait_for(stored, 30.0, "every room's poses in the building's store")
        for room, seqs in published.items():
            key = f"lab/{room}/history/objects/obj-{room}/trajectory"
            assert [(row[4], row[5]) for row in ask(app, key)[key]["rows"]] == [(s, room) for s in seqs]
    finally:
        terminate_all([process])
    said = log.read_text()
    assert "keeping rooms east, west, hall; answering lab/building/history/**, lab/east/history/**" in said
    assert "storing into postgresql://…@127.0.0.1" in said and process.returncode == 0
    check = backend(database)
    try:
        assert check.counts()["poses"] == 9
    finally:
        check.close()


def test_an_older_schema_is_migrated_and_its_rows_stay_readable(database: str) -> None:
    with psycopg.connect(database, autocommit=True) as old:  # what roomsense wrote before rooms and versions
        for statement in MIGRATIONS[0]:
            old.execute(statement)
        old.execute(
            "INSERT INTO poses VALUES ('a', 1, 100.0, 100.1, 1.0, 2.0, NULL, 1.0, 'rigid', %s)",
            (b'{"type":"pose","object":"a","seq":1}',),
        )
        old.execute(
            "INSERT INTO events VALUES ('context', 'context', 'a', 1, 'zone-entered', 100.0, 100.1, 'stage', %s)",
            (b'{"type":"zone-entered","object":"a","seq":1,"time":100.0,"zone":"stage"}',),
        )
    store = backend(database)
    try:
        assert store.trajectory("a", 0.0, 1e12, 10) == [(100.0, 1.0, 2.0, None, 1, "")]
        spent = HistoryQueries(store).answer(["objects", "a", "zones"], {"from": "0", "to": "110"}, now=1e9)
        assert b'"stage":{"seconds":10.0,"intervals":[[100.0,110.0]],"room":""}' in spent
    finally:
        store.close()
    with psycopg.connect(database) as conn:
        assert conn.execute("SELECT version FROM roomsense_schema").fetchall() == [(len(MIGRATIONS),)]
