"""One history for a building: one store over every room, rows that know their room, handovers, stores per room.

Real routers (the building's and three rooms', linked), real sessions and SQLite files; objects walk from
room to room as their agents do (:class:`~.building.Walker`).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.history.errors import ScopeError
from roomsense.agents.history.scope import HistoryScope, history_scope
from roomsense.agents.runtime import open_router, put_message, stamp
from roomsense.agents.runtime.deployment import load_building
from roomsense.protocol.messages import ObjectEnteredRoom, ObjectLeftRoom, ZoneEntered, ZoneLeft

from ...support.rooms import write_deployment
from ...support.waiting import wait_for
from .building import ROOMS, House, Walker, ask, building_text, house, sees, start_store, stored_seqs


@pytest.fixture
def home(tmp_path: Path) -> Iterator[House]:
    yield from house(tmp_path, building_text("sqlite:///var/history.sqlite3"))


class Context:
    """A room's context agent as its events show it: its own counter, under ``<site>/<room>/context/events``."""

    def __init__(self, session: zenoh.Session, room: str) -> None:
        self.session, self.room = session, room
        self.seq = 0

    def say(self, cls: type, **fields: Any) -> float:
        self.seq += 1
        now, hlc, timestamp = stamp(self.session)
        event = cls(seq=self.seq, time=now, hlc=hlc, **fields)
        put_message(self.session, f"lab/{self.room}/context/events", event, timestamp=timestamp)
        return now


def walk_east_to_west(h: House, store: HistoryAgent) -> tuple[Walker, list[int], float]:
    """``cart`` makes 5 poses in east, is handed over to west and makes 5 more; returns it, its numbers and the
    time between its last pose in east and its first in west."""
    walker = h.walker("cart", "east")
    wait_for(lambda: store.ingest.admission and store.ingest.admission.sources.alive("cart"), 20.0, "cart's token")
    east = [walker.pose(20.0 + i, 50.0) for i in range(5)]
    walker.hand_over("west")
    handed = stamp(walker.session)[0]
    west = [walker.pose(30.0 + i, 60.0) for i in range(5)]
    expected = [p.seq for p in east] + [east[-1].seq + 1, east[-1].seq + 2] + [p.seq for p in west]
    wait_for(lambda: stored_seqs(store.backend, "cart") == expected, 20.0, "every message of cart stored")
    return walker, expected, handed


def test_one_store_keeps_every_room_and_answers_each_room_and_the_building(
    home: House, sqlite_backend: SqliteBackend
) -> None:
    scope = HistoryScope.building(home.building)
    assert scope.rooms == ("east", "west", "hall") and scope.whole_site
    assert scope.subscriptions() == (["lab/*/objects/*/*"], ["lab/*/context/events", "lab/*/floor/*/events"])
    store = start_store(home, scope, sqlite_backend)
    try:
        east, west = Context(home.session("east"), "east"), Context(home.session("west"), "west")
        app = home.session("hall")  # an app on a third room's router asks for everything
        sees(app, "lab/building/agents/history/main")
        # The building context's own events match lab/*/context/events too: not a room's, left alone.
        east.session.put("lab/building/context/events", b'{"type":"object-changed-room","object":"cart"}')
        entered = east.say(ZoneEntered, object="cart", zone="stage")
        walker, expected, handed = walk_east_to_west(home, store)
        left = east.say(ObjectLeftRoom, object="cart", to_room="west")
        west.say(ObjectEnteredRoom, object="cart", from_room="east")
        in_west = west.say(ZoneEntered, object="cart", zone="stage")
        west_left = west.say(ZoneLeft, object="cart", zone="stage")
        wait_for(lambda: sqlite_backend.counts()["events"] == 2 + 5, 20.0, "the events stored")
        assert store.garbage.total == 0, store.garbage.by_reason

        # One continuous trajectory over the rooms, each row with its room.
        whole = ask(app, "lab/building/history/objects/cart/trajectory")
        (trajectory,) = whole.values()
        assert trajectory["fields"] == ["t", "x", "y", "heading", "seq", "room"]
        assert [row[4] for row in trajectory["rows"]] == [s for s in expected if s not in expected[5:7]]
        assert [row[5] for row in trajectory["rows"]] == ["east"] * 5 + ["west"] * 5

        # lab/*/history/… asks every store's every queryable: one reply per room and one for the building.
        every = ask(app, "lab/*/history/objects/cart/trajectory?format=columns")
        assert sorted(every) == [f"lab/{room}/history/objects/cart/trajectory" for room in sorted(["building", *ROOMS])]
        assert every["lab/east/history/objects/cart/trajectory"]["room"] == ["east"] * 5
        assert every["lab/west/history/objects/cart/trajectory"]["room"] == ["west"] * 5
        assert every["lab/hall/history/objects/cart/trajectory"]["count"] == 0

        # Where was it: the room with the pose.
        at = ask(app, f"lab/building/history/objects/cart/at?t={handed}")["lab/building/history/objects/cart/at"]
        assert at["room"] == "east" and at["pose"]["seq"] == expected[4] and at["pose"]["room"] == "east"
        now = ask(app, "lab/building/history/objects/cart/at?t=now()")["lab/building/history/objects/cart/at"]
        assert now["room"] == "west" and now["pose"]["seq"] == expected[-1]
        assert (
            ask(app, "lab/east/history/objects/cart/at?t=now()")["lab/east/history/objects/cart/at"]["room"] == "east"
        )

        # Events carry their room; the handover's own events are in the rooms they were said in.
        events = ask(app, "lab/building/history/objects/cart/events?stream=object")
        (said,) = events.values()
        assert [(e["type"], e["room"]) for e in said] == [("object-leaving", "east"), ("object-entering", "west")]

        # Time in zones across rooms: each room's stage on its own, the one left closed by object-left-room.
        zones = ask(app, "lab/building/history/objects/cart/zones?from=0")["lab/building/history/objects/cart/zones"]
        assert sorted(zones["zones"]) == ["east/stage", "west/stage"]
        assert zones["zones"]["east/stage"]["intervals"] == [[entered, left]]
        assert zones["zones"]["east/stage"]["room"] == "east"
        assert zones["zones"]["west/stage"]["seconds"] == pytest.approx(west_left - in_west)
        only_east = ask(app, "lab/east/history/objects/cart/zones?from=0")["lab/east/history/objects/cart/zones"]
        assert list(only_east["zones"]) == ["stage"] and only_east["zones"]["stage"]["room"] == "east"
        visitors = ask(app, "lab/building/history/zones/stage/objects?from=0")[
            "lab/building/history/zones/stage/objects"
        ]
        assert visitors["objects"]["cart"]["rooms"] == ["east", "west"]
        assert visitors["objects"]["cart"]["seconds"] == pytest.approx((left - entered) + (west_left - in_west))
        listed = ask(app, "lab/west/history/objects")["lab/west/history/objects"]
        assert [(o["object"], o["poses"]) for o in listed] == [("cart", 5)]

        # After the handover only the object's own source speaks for it, in its new room too.
        stranger = home.session("west")
        forged = walker.pose(99.0, 99.0, publish=False)

        def refused() -> object:
            # Put again until it is heard: a new session learns of the store's subscription a moment after it opens.
            _, _, timestamp = stamp(stranger)
            put_message(stranger, "lab/west/objects/cart/pose", forged, timestamp=timestamp)
            return store.garbage.by_reason.get("spoofed")

        wait_for(refused, 20.0, "the stranger's pose refused")
        assert forged.seq not in stored_seqs(sqlite_backend, "cart")
        walker.close()
    finally:
        store.close()


def test_gap_repair_across_a_handover_asks_the_ring_where_the_object_is(
    home: House, sqlite_backend: SqliteBackend
) -> None:
    scope = HistoryScope.building(home.building)
    store = start_store(home, scope, sqlite_backend)
    try:
        walker = home.walker("stand", "east")
        wait_for(lambda: store.ingest.admission.sources.alive("stand"), 20.0, "stand's token")  # type: ignore[union-attr]
        seen = [walker.pose(10.0, 10.0).seq]
        missed = [walker.pose(11.0 + i, 10.0, publish=False).seq for i in range(3)]  # the store never got these
        walker.hand_over("west")
        after = [walker.pose(40.0 + i, 10.0).seq for i in range(3)]
        everything = [*seen, *missed, missed[-1] + 1, missed[-1] + 2, *after]
        wait_for(lambda: stored_seqs(sqlite_backend, "stand") == everything, 20.0, "the gap filled from the ring")
        rows = sqlite_backend.trajectory("stand", 0.0, float("inf"), 100)
        assert [(seq, room) for *_, seq, room in rows] == [(s, "east") for s in [*seen, *missed]] + [
            (s, "west") for s in after
        ]
        assert store.backfilled >= len(missed) and store.lost == 0
        said = sqlite_backend.events("stand", 0.0, float("inf"), stream="object")
        assert [(msgspec.json.decode(payload)["type"], room) for payload, room in said] == [
            ("object-leaving", "east"),
            ("object-entering", "west"),
        ]
    finally:
        store.close()


def own_west(tmp_path: Path, db: str = "sqlite:///var/history.sqlite3") -> str:
    return building_text(db, own={"west": "sqlite:///var/west.sqlite3"})


@pytest.fixture
def split_home(tmp_path: Path) -> Iterator[House]:
    yield from house(tmp_path, own_west(tmp_path))


def test_a_room_with_a_store_of_its_own_is_left_out_of_the_buildings_and_no_query_is_answered_twice(
    split_home: House, tmp_path: Path
) -> None:
    h = split_home
    building_scope = HistoryScope.building(h.building)
    west_scope = HistoryScope.own_room(h.building, "west")
    assert building_scope.rooms == ("east", "hall") and not building_scope.whole_site
    assert building_scope.subscriptions()[0] == ["lab/east/objects/*/*", "lab/hall/objects/*/*"]
    assert west_scope.rooms == ("west",) and west_scope.view.history.db == "sqlite:///var/west.sqlite3"
    with pytest.raises(ScopeError, match=r"room 'east' has no history of its own .* --room building"):
        HistoryScope.own_room(h.building, "east")
    whole, west_db = SqliteBackend(f"sqlite:///{tmp_path}/b.sqlite3"), SqliteBackend(f"sqlite:///{tmp_path}/w.sqlite3")
    building_store, west_store = start_store(h, building_scope, whole), start_store(h, west_scope, west_db)
    try:
        app = h.session("hall")
        sees(app, "lab/building/agents/history/main")
        sees(app, "lab/west/agents/history/main")
        walker = h.walker("cart", "east")
        for store in (building_store, west_store):
            wait_for(lambda s=store: s.ingest.admission.sources.alive("cart"), 20.0, "cart's token")  # type: ignore[misc]
        first = [walker.pose(10.0 + i, 10.0).seq for i in range(3)]
        walker.hand_over("west")
        middle = [walker.pose(50.0 + i, 10.0).seq for i in range(3)]
        walker.hand_over("east")
        last = [walker.pose(20.0 + i, 10.0).seq for i in range(3)]
        leaving, entering = first[-1] + 1, first[-1] + 2
        back_leaving, back_entering = middle[-1] + 1, middle[-1] + 2
        east_seqs = [*first, leaving, back_entering, *last]
        wait_for(lambda: stored_seqs(whole, "cart") == east_seqs, 20.0, "east's messages in the building's store")
        wait_for(
            lambda: stored_seqs(west_db, "cart") == [entering, *middle, back_leaving], 20.0, "west's in its own store"
        )
        # The numbers the object published in west are the west store's: the building's store misses nothing.
        wait_for(lambda: not building_store.gaps.get("cart").missing, 20.0, "no gap left in the building's store")
        assert building_store.lost == 0 and west_store.lost == 0

        replies: list[str] = [str(r.ok.key_expr) for r in app.get("lab/*/history/objects") if r.ok is not None]
        assert sorted(replies) == [f"lab/{room}/history/objects" for room in ("building", "east", "hall", "west")]
        answered = ask(app, "lab/*/history/objects/cart/trajectory")
        assert [row[5] for row in answered["lab/west/history/objects/cart/trajectory"]["rows"]] == ["west"] * 3
        assert {row[5] for row in answered["lab/building/history/objects/cart/trajectory"]["rows"]} == {"east"}
        walker.close()
    finally:
        west_store.close()
        building_store.close()
        whole.close()
        west_db.close()


def test_which_store_a_command_runs(split_home: House) -> None:
    folder = split_home.folder
    assert history_scope(folder, "building").rooms == ("east", "hall")
    assert history_scope(folder, "west").served[0].key == "lab/west/history/**"
    with pytest.raises(ScopeError, match=r"a building of 3 rooms \(east, west, hall\): say which store with --room"):
        history_scope(folder, None)
    with pytest.raises(ScopeError, match="room 'hall' has no history of its own"):
        history_scope(folder, "hall")


def test_a_cut_router_link_is_backfilled_when_it_comes_back(tmp_path: Path, sqlite_backend: SqliteBackend) -> None:
    folder = write_deployment(tmp_path / "building", building_text("sqlite:///var/history.sqlite3"))
    building = load_building(folder)
    with open_router(building.room("east")), open_router(building.room("hall")):
        hub = open_router(building.site_view())
        h = House(folder, building)
        try:
            scope = HistoryScope.building(building)
            # The store on hall's router: east's samples reach it through the building router, two hops.
            store = HistoryAgent(scope.view, sqlite_backend, scope=scope, backfill_delay_s=0.05)
            store.start(h.session("hall"))
            try:
                walker = h.walker("cart", "east")
                admission = store.ingest.admission
                assert admission is not None
                wait_for(lambda: admission.sources.alive("cart"), 20.0, "cart's token through two routers")
                before = [walker.pose(10.0 + i, 10.0).seq for i in range(3)]
                wait_for(lambda: stored_seqs(sqlite_backend, "cart") == before, 20.0, "the first poses")
                hub.close()  # the link between the rooms is cut
                wait_for(lambda: not admission.sources.alive("cart"), 30.0, "cart's token gone with the link")
                during = [walker.pose(20.0 + i, 10.0).seq for i in range(3)]
                hub = open_router(building.site_view())
                wait_for(lambda: admission.sources.alive("cart"), 60.0, "the link back and cart's token with it")
                after = [walker.pose(30.0 + i, 10.0).seq for i in range(3)]
                everything = [*before, *during, *after]
                wait_for(lambda: stored_seqs(sqlite_backend, "cart") == everything, 30.0, "the gap backfilled")
                assert store.lost == 0
            finally:
                store.close()
        finally:
            h.close()
            hub.close()
