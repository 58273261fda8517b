"""Which rooms a history store keeps, what it listens to and which history queries it answers.

Three kinds of store, one rule: every room's samples are kept by exactly one store, and
every history key is answered by exactly one store.

* **A single room** (a single-room deployment): it keeps its room and answers
  ``<site>/<room>/history/**`` from every row of its database, as it always did.
* **The building's store** (``roomsense agent history --room building``): it keeps every room
  of the building that has no ``[rooms.history]`` of its own, with one site-wide subscription
  (``<site>/*/objects/*/*`` …) when that is every room, else one per room kept. It answers
  ``<site>/building/history/**`` from every row of its database (the whole building: in a
  database several stores share, the other stores' rooms too) and ``<site>/<room>/history/**``
  of each room it keeps, from that room's rows.
* **A room's own store** (a room with ``[rooms.history]``): it keeps that room and answers
  its ``<site>/<room>/history/**``, from the room's rows (and rows stored before rooms were
  recorded, ``room = ""``); the building's store leaves the room out.

Tokens and state queries are site-wide for a building's stores: an object that moves keeps one
numbering and one source across rooms, and its ring is asked wherever it is now.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import msgspec

from roomsense.agents.runtime.deployment import load_building, load_deployment, locate_deployment
from roomsense.protocol.building import BUILDING_ROOM, Building, is_building
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.keys import Keys

from .errors import ScopeError


@dataclass(frozen=True)
class Served:
    """One history queryable of a store: ``<site>/<room>/history/**``, and the rooms its answers read."""

    site: str
    room: str
    """The room chunk of its key (``building`` for the building's)."""
    rooms: tuple[str, ...] | None
    """The rooms whose rows its answers read; ``None``: every row of the database."""
    building: bool = False
    """It answers for the building: zones, which are per room, are named with their room (``<room>/<zone>``)."""

    @property
    def key(self) -> str:
        return Keys.of(self.site, self.room).history_queryable()

    def path_of(self, asked: str) -> list[str] | None:
        """The chunks after ``history/`` of a key asked through this queryable (its room chunk may be ``*``);
        ``None`` when the key is not one this queryable can answer."""
        chunks = asked.split("/")
        if len(chunks) < 4 or chunks[0] != self.site or chunks[1] not in (self.room, "*") or chunks[2] != "history":
            return None
        return chunks[3:]

    def reply_key(self, path: list[str]) -> str:
        """The concrete key of an answer (a query for ``<site>/*/history/…`` gets one answer per room)."""
        return "/".join((self.site, self.room, "history", *path))


@dataclass(frozen=True)
class HistoryScope:
    """The rooms a store keeps and the queries it answers; made by :meth:`single_room`, :meth:`building` or
    :meth:`own_room`."""

    view: Deployment
    """The deployment the store runs on: its prefix (token, session), settings and what its samples are checked
    against (a building's store: every room's objects and layout)."""
    rooms: tuple[str, ...]
    """The rooms whose samples the store keeps."""
    served: tuple[Served, ...]
    site_wide: bool
    """Tokens and state queries over every room of the site (``<site>/*/…``), not the view's room only."""
    whole_site: bool
    """The store keeps every room: one subscription per stream over ``<site>/*`` instead of one per room."""

    @classmethod
    def single_room(cls, deployment: Deployment) -> HistoryScope:
        return cls(
            view=deployment,
            rooms=(deployment.room,),
            served=(Served(deployment.site, deployment.room, None),),
            site_wide=False,
            whole_site=False,
        )

    @classmethod
    def building(cls, building: Building) -> HistoryScope:
        """The building's store: every room without a history of its own."""
        kept = tuple(room.id for room in building.rooms if room.history is None)
        site = building.site
        served = (Served(site, BUILDING_ROOM, None, building=True), *(Served(site, room, (room,)) for room in kept))
        return cls(
            view=_with_every_room(building, building.site_view()),
            rooms=kept,
            served=served,
            site_wide=True,
            whole_site=len(kept) == len(building.rooms),
        )

    @classmethod
    def own_room(cls, building: Building, room_id: str) -> HistoryScope:
        """A room's own store; the room must have a ``[rooms.history]`` (else the building's store keeps it)."""
        room = building.room_config(room_id)
        if room.history is None:
            raise ScopeError(
                f"room {room_id!r} has no history of its own (no [rooms.history] in its [[rooms]] entry): the"
                f" building's store keeps it (roomsense agent history --room {BUILDING_ROOM}); give the room a"
                " [rooms.history] table to run a store of its own"
            )
        return cls(
            view=_with_every_room(building, building.room(room_id)),
            rooms=(room_id,),
            served=(Served(building.site, room_id, (room_id, "")),),
            site_wide=True,
            whole_site=False,
        )

    # ---------------------------------------------------------------- keys

    @property
    def keys(self) -> Keys:
        """The keys samples, tokens and state queries are read with: site-wide for a building's stores."""
        return Keys.site_wide(self.view.site) if self.site_wide else self.view.keys

    def subscriptions(self) -> tuple[list[str], list[str]]:
        """``(object streams, context and floor events)``: the key expressions the store subscribes to."""
        if self.whole_site:
            rooms = [Keys.site_wide(self.view.site)]
        elif self.site_wide:
            rooms = [Keys.of(self.view.site, room) for room in self.rooms]
        else:
            rooms = [self.view.keys]
        objects = [f"{keys.prefix}/objects/*/*" for keys in rooms]
        events = [key for keys in rooms for key in (keys.context_events(), keys.floor_events("*"))]
        return objects, events

    def keeps(self, room: str) -> bool:
        return room in self.rooms

    def describe(self) -> str:
        """What the store keeps and answers, for its start line ("" for a single room: its prefix says it)."""
        answers = ", ".join(served.key for served in self.served)
        if not self.site_wide:
            return ""
        kept = ", ".join(self.rooms) if self.rooms else "none (every room has a store of its own)"
        return f"keeping rooms {kept}; answering {answers}"


def history_scope(path: str | Path | None = None, room: str | None = None) -> HistoryScope:
    """The scope of the store ``roomsense agent history -d PATH [--room ROOM]`` runs: a single room's deployment
    as it is; in a building, ``building`` (the building's store, also when the building has a single room and
    none is named) or a room with a ``[rooms.history]`` of its own."""
    file = locate_deployment(path)
    try:
        raw = file.read_bytes()
    except OSError:
        raw = b""  # the loader says what is wrong with the file
    if not is_building(raw):
        return HistoryScope.single_room(load_deployment(file, room=room))
    building = load_building(file)
    if not room and len(building.rooms) > 1:
        raise ScopeError(
            f"{file} is a building of {len(building.rooms)} rooms ({', '.join(building.room_ids)}): say which store"
            f" with --room {BUILDING_ROOM} (the building's one store) or --room ROOM (a room with a [rooms.history]"
            " of its own)"
        )
    if not room or room == BUILDING_ROOM:
        return HistoryScope.building(building)
    return HistoryScope.own_room(building, room)


def _with_every_room(building: Building, view: Deployment) -> Deployment:
    """``view`` with every room's objects, terminals and layout: objects move between rooms, so a store checks a
    sample against the whole building (its objects, and bounds holding every room's carpets, floors, tag grids and
    zones; these matter to the validation only here, so their ids may repeat across rooms)."""
    rooms = building.rooms
    return msgspec.structs.replace(
        view,
        carpets=building.carpets(),
        objects=tuple(obj for room in rooms for obj in room.objects),
        terminals=tuple(terminal for room in rooms for terminal in room.terminals),
        zones=tuple(zone for room in rooms for zone in room.zones),
        floors=tuple(floor for room in rooms for floor in room.floors),
        tag_grids=tuple(grid for room in rooms for grid in room.tag_grids),
    )
