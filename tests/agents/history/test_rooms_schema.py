"""Rows that know their room: the SQLite migration, what is unique per room, and what the answers say of rooms."""

from __future__ import annotations

from pathlib import Path

import msgspec

from roomsense.agents.history.backends.sqlite import MIGRATIONS, SqliteBackend
from roomsense.agents.history.queries import HistoryQueries, event_with_room, with_room
from roomsense.agents.history.records import event_row, pose_row
from roomsense.agents.runtime.sqlite import migrate, open_sqlite
from roomsense.protocol import codec
from roomsense.protocol.messages import ObjectLeftRoom, ObjectLost, Pose, ZoneEntered, ZoneLeft


def pose(seq: int, t: float, room: str = "") -> Pose:
    return Pose(
        object="a",
        seq=seq,
        time=t,
        x=float(seq),
        y=0.0,
        heading=None,
        sigma_xy=1.0,
        sigma_heading=None,
        readers=("R1",),
        estimator="rigid",
        room=room,
    )


def context(event: object, room: str) -> object:
    return event_row("context", "context", event, codec.encode(event), 0.0, room)


def test_a_database_of_an_older_roomsense_is_migrated_and_its_rows_stay_readable(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite3"
    old = open_sqlite(path)
    assert migrate(old, MIGRATIONS[:2]) == 2
    old.execute(
        "INSERT INTO poses VALUES ('a', 1, 100.0, 100.1, 1.0, 0.0, NULL, 1.0, 'rigid', ?)",
        (codec.encode(pose(1, 100.0)),),
    )
    entered = ZoneEntered(object="a", seq=1, time=100.0, zone="stage")
    old.execute(
        "INSERT INTO events VALUES ('context', 'context', 'a', 1, 'zone-entered', 100.0, 100.1, 'stage', ?)",
        (codec.encode(entered),),
    )
    old.commit()
    old.close()
    backend = SqliteBackend(f"sqlite:///{path}")
    try:
        assert open_sqlite(path).execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS)
        assert backend.trajectory("a", 0.0, 1e12, 10) == [(100.0, 1.0, 0.0, None, 1, "")]
        assert backend.last_seqs() == {"a": 1}
        # The old context event is still unique: written again it is a duplicate.
        assert backend.write([context(entered, "")]).duplicates == 1
        spent = msgspec.json.decode(HistoryQueries(backend).answer(["objects", "a", "zones"], {"to": "110"}, now=1e9))
        assert spent["zones"] == {"stage": {"seconds": 10.0, "intervals": [[100.0, 110.0]], "room": ""}}
        at = msgspec.json.decode(HistoryQueries(backend).answer(["objects", "a", "at"], {"t": "200"}))
        assert at["room"] == "" and at["pose"]["seq"] == 1
    finally:
        backend.close()


def test_each_rooms_context_counts_on_its_own_and_an_objects_numbers_run_across_rooms(tmp_path: Path) -> None:
    backend = SqliteBackend(f"sqlite:///{tmp_path}/h.sqlite3")
    try:
        east = ZoneEntered(object="a", seq=7, time=100.0, zone="stage")
        west = ZoneEntered(object="a", seq=7, time=101.0, zone="stage")  # west's context's own 7th event
        assert backend.write([context(east, "east"), context(west, "west")]).inserted == 2
        assert backend.write([context(east, "east")]).duplicates == 1
        moved = [pose(1, 100.0, "east"), pose(2, 101.0, "west")]
        rows = [pose_row(p, codec.encode(p), p.time, p.room) for p in moved]
        assert backend.write(rows).inserted == 2
        again = pose(2, 101.0, "west")  # the same number heard under another room's key is the same message
        assert backend.write([pose_row(again, codec.encode(again), 101.0, "east")]).duplicates == 1
        assert backend.seqs("a") == [1, 2]
        assert [row[5] for row in backend.trajectory("a", 0.0, 1e12, 10)] == ["east", "west"]
    finally:
        backend.close()


def test_zones_are_per_room_and_the_buildings_answers_name_them_with_their_room(tmp_path: Path) -> None:
    backend = SqliteBackend(f"sqlite:///{tmp_path}/h.sqlite3")
    try:
        backend.write(
            [
                context(ZoneEntered(object="a", seq=1, time=100.0, zone="stage"), "east"),
                context(ObjectLeftRoom(object="a", seq=2, time=110.0, to_room="west"), "east"),
                context(ZoneEntered(object="a", seq=1, time=112.0, zone="stage"), "west"),
                context(ZoneLeft(object="a", seq=2, time=120.0, zone="stage"), "west"),
                context(ObjectLost(object="a", seq=3, time=125.0), "west"),  # closes nothing of east's
                context(ZoneEntered(object="b", seq=4, time=100.0, zone="stage"), "west"),
            ]
        )
        building = HistoryQueries(backend, building=True)
        spent = msgspec.json.decode(building.answer(["objects", "a", "zones"], {"from": "0", "to": "200"}, now=1e9))
        assert spent["zones"] == {
            "east/stage": {"seconds": 10.0, "intervals": [[100.0, 110.0]], "room": "east"},
            "west/stage": {"seconds": 8.0, "intervals": [[112.0, 120.0]], "room": "west"},
        }
        east = HistoryQueries(backend, rooms=("east",))
        only = msgspec.json.decode(east.answer(["objects", "a", "zones"], {"from": "0", "to": "200"}, now=1e9))
        assert only["zones"] == {"stage": {"seconds": 10.0, "intervals": [[100.0, 110.0]], "room": "east"}}
        visitors = msgspec.json.decode(building.answer(["zones", "stage", "objects"], {"to": "200"}, now=1e9))
        assert visitors["objects"]["a"] == {
            "seconds": 18.0,
            "intervals": [[100.0, 110.0], [112.0, 120.0]],
            "rooms": ["east", "west"],
        }
        assert visitors["objects"]["b"]["rooms"] == ["west"]
        in_east = msgspec.json.decode(building.answer(["zones", "stage", "objects"], {"room": "east"}, now=1e9))
        assert list(in_east["objects"]) == ["a"] and in_east["objects"]["a"]["seconds"] == 10.0
    finally:
        backend.close()


def test_stored_json_names_its_room() -> None:
    plain = codec.encode(pose(1, 1.0))
    assert msgspec.json.decode(with_room(plain, "east"))["room"] == "east"
    named = codec.encode(pose(1, 1.0, "west"))
    assert with_room(named, "east") == named  # the pose says where it was made
    older = plain.replace(b',"room":""', b"")
    assert msgspec.json.decode(with_room(older, "east"))["room"] == "east"
    assert with_room(plain, "") == plain
    event = codec.encode(ZoneEntered(object="a", seq=1, time=1.0, zone="stage"))
    assert msgspec.json.decode(event_with_room(event, "east"))["room"] == "east"
    left = codec.encode(ObjectLeftRoom(object="a", seq=1, time=1.0, to_room="west"))
    assert msgspec.json.decode(event_with_room(left, "east")) == {**msgspec.json.decode(left), "room": "east"}
