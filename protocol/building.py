"""A building: rooms of one site, each with its router, federated by Zenoh's own routing.

A building's ``deployment.toml`` names the site, the building router (``[zenoh] router_listen``), the
settings every room shares (``[zenoh]`` TLS and users, ``[history]``, ``[context]``, ``[agent]``,
``[validation]``) and its rooms (``[[rooms]]``). A room has an id, its own router (``router_listen``;
the room's agents connect there), its KQML facilitator (``[rooms.kqml]``), optionally a history of its
own, and what a single-room deployment holds: carpets, tags, objects, zones, floors, tag grids and
terminals. A room's router connects to the building router unless ``router_links`` names other routers
(any topology Zenoh allows: a chain, a ring, none). A room named ``building`` is not allowed: the
building's own keys live under ``<site>/building``.

Every agent of a room sees the room as a single-room :class:`~.deployment.Deployment`
(:meth:`Building.room`): the prefix ``<site>/<room>``, the room's router, its zones and floors. Objects
are listed in the room they start in and may move: a room's view holds every carpet of the building,
each marked with the room it lies in (:attr:`~.deployment.Carpet.room`), so an object's agent knows
when a pose puts it in another room. This module decodes text only, like :mod:`.deployment`.
"""

from __future__ import annotations

from typing import Any, NoReturn

import msgspec

from .configbase import ConfigStruct
from .deployment import (
    Carpet,
    ContextConfig,
    Deployment,
    HistoryConfig,
    KqmlConfig,
    ObjectAgentConfig,
    ObjectConfig,
    TagEntry,
    ValidationConfig,
    WebConfig,
    ZenohConfig,
    Zone,
    validate_contents,
    validate_settings,
    with_hint,
)
from .errors import ConfigError
from .floor.config import FloorConfig
from .keys import check_chunk
from .location.config import TagGridConfig, TerminalConfig

BUILDING_ROOM = "building"
"""The key chunk of the building's own keys (``<site>/building/context/…``); no room may take it."""


class RoomConfig(ConfigStruct, frozen=True):
    """One room of a building."""

    id: str
    router_listen: tuple[str, ...]
    """The endpoints of the room's router."""
    description: str = ""
    connect: tuple[str, ...] = ()
    """Where the room's agents connect (default: the room's router, ``0.0.0.0`` read as ``127.0.0.1``)."""
    router_links: tuple[str, ...] | None = None
    """The routers the room's router connects to (default: the building router's endpoints)."""
    kqml: KqmlConfig = KqmlConfig()
    history: HistoryConfig | None = None
    """A history store of the room's own; by default the building's one store keeps every room."""
    context: ContextConfig | None = None
    carpets: tuple[Carpet, ...] = ()
    tags: tuple[TagEntry, ...] = ()
    tag_map_file: str = ""
    objects: tuple[ObjectConfig, ...] = ()
    zones: tuple[Zone, ...] = ()
    floors: tuple[FloorConfig, ...] = ()
    tag_grids: tuple[TagGridConfig, ...] = ()
    terminals: tuple[TerminalConfig, ...] = ()


class Building(ConfigStruct, frozen=True):
    site: str
    rooms: tuple[RoomConfig, ...]
    description: str = ""
    zenoh: ZenohConfig = ZenohConfig()
    """The building router (``router_listen``), where building-wide agents and apps connect (``connect``),
    and the TLS and user settings every room's agents share."""
    history: HistoryConfig = HistoryConfig()
    kqml: KqmlConfig = KqmlConfig(port=6210)
    """The building context agent's KQML facilitator."""
    context: ContextConfig = ContextConfig()
    agent: ObjectAgentConfig = ObjectAgentConfig()
    validation: ValidationConfig = ValidationConfig()
    web: WebConfig = WebConfig()
    root: str = ""
    """The folder the building was loaded from (set by the loader, never in the file)."""

    @property
    def room_ids(self) -> tuple[str, ...]:
        return tuple(room.id for room in self.rooms)

    def room_config(self, room_id: str) -> RoomConfig:
        for room in self.rooms:
            if room.id == room_id:
                return room
        raise ConfigError(f"no room {room_id!r} in the building (its rooms: {', '.join(self.room_ids)})")

    def room_of_object(self, object_id: str) -> str:
        """The room an object is listed in (the room it starts in)."""
        for room in self.rooms:
            if any(obj.id == object_id for obj in room.objects):
                return room.id
        raise ConfigError(f"no object {object_id!r} in any room of the building")

    def carpets(self) -> tuple[Carpet, ...]:
        """Every carpet of the building, each marked with its room."""
        return tuple(msgspec.structs.replace(c, room=room.id) for room in self.rooms for c in room.carpets)

    def room(self, room_id: str) -> Deployment:
        """The room as its agents see it: a single-room deployment under ``<site>/<room>``."""
        room = self.room_config(room_id)
        zenoh = msgspec.structs.replace(
            self.zenoh,
            connect=room.connect or tuple(connectable(e) for e in room.router_listen),
            router_listen=room.router_listen,
            router_connect=(
                room.router_links
                if room.router_links is not None
                else tuple(connectable(e) for e in self.zenoh.router_listen)
            ),
        )
        others = tuple(c for c in self.carpets() if c.room != room.id)
        own = tuple(msgspec.structs.replace(c, room=room.id) for c in room.carpets)
        return Deployment(
            site=self.site,
            room=room.id,
            description=room.description or self.description,
            zenoh=zenoh,
            history=room.history or self.history,
            kqml=room.kqml,
            context=room.context or self.context,
            agent=self.agent,
            validation=self.validation,
            web=self.web,
            carpets=own + others,
            tags=room.tags,
            tag_map_file=room.tag_map_file,
            objects=room.objects,
            zones=room.zones,
            floors=room.floors,
            tag_grids=room.tag_grids,
            terminals=room.terminals,
            visitors=tuple(obj.id for other in self.rooms if other.id != room.id for obj in other.objects),
            root=self.root,
        )

    def site_view(self) -> Deployment:
        """The building as one deployment under ``<site>/building``, for building-wide agents and the router.

        It connects to the building router; its objects are every room's (ids are the building's).
        """
        return Deployment(
            site=self.site,
            room=BUILDING_ROOM,
            description=self.description,
            zenoh=self.zenoh,
            history=self.history,
            kqml=self.kqml,
            context=self.context,
            agent=self.agent,
            validation=self.validation,
            web=self.web,
            carpets=self.carpets(),
            objects=tuple(obj for room in self.rooms for obj in room.objects),
            terminals=tuple(terminal for room in self.rooms for terminal in room.terminals),
            root=self.root,
        )


def single_room_building(deployment: Deployment) -> Building:
    """A single-room deployment as a building of that one room (its router is the room's; no building router)."""
    z = deployment.zenoh
    room = RoomConfig(
        id=deployment.room,
        router_listen=z.router_listen,
        description=deployment.description,
        connect=z.connect,
        router_links=z.router_connect,
        kqml=deployment.kqml,
        carpets=deployment.carpets,
        tags=deployment.tags,
        tag_map_file=deployment.tag_map_file,
        objects=deployment.objects,
        zones=deployment.zones,
        floors=deployment.floors,
        tag_grids=deployment.tag_grids,
        terminals=deployment.terminals,
    )
    return Building(
        site=deployment.site,
        rooms=(room,),
        description=deployment.description,
        zenoh=msgspec.structs.replace(z, router_listen=()),
        history=deployment.history,
        context=deployment.context,
        agent=deployment.agent,
        validation=deployment.validation,
        web=deployment.web,
        root=deployment.root,
    )


def connectable(endpoint: str) -> str:
    """The endpoint a client on this host connects to for a listen endpoint (``0.0.0.0`` → ``127.0.0.1``)."""
    proto, sep, address = endpoint.partition("/")
    host, colon, port = address.rpartition(":")
    if sep and colon and host in ("0.0.0.0", "[::]"):
        return f"{proto}/127.0.0.1:{port}"
    return endpoint


def is_building(raw: bytes | str) -> bool:
    """Whether deployment TOML describes a building (it has ``[[rooms]]``)."""
    try:
        table: dict[str, Any] = msgspec.toml.decode(raw)
    except msgspec.DecodeError:
        return False
    return isinstance(table, dict) and "rooms" in table


def parse_building(raw: bytes | str, *, source: str = "<string>", root: str = "") -> Building:
    """Decode and validate a building's TOML; errors carry ``source`` and the field path."""
    try:
        building = msgspec.toml.decode(raw, type=Building)
    except msgspec.ValidationError as exc:
        message, at, path = str(exc).partition(" - at `")
        path = path.rstrip("`") if at else "$"
        raise ConfigError(with_hint(message, path, Building), source=source, path=path) from None
    except msgspec.DecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=source) from None
    building = msgspec.structs.replace(building, root=root)
    _validate_building(building, source)
    return building


def _validate_building(b: Building, source: str) -> None:
    def fail(path: str, message: str) -> NoReturn:
        raise ConfigError(message, source=source, path=path)

    if not b.rooms:
        fail("$.rooms", "a building needs at least one room")
    try:
        check_chunk(b.site, "site")
    except ValueError as exc:
        fail("$.site", str(exc))
    validate_settings(b.site_view(), fail)
    carpet_ids = {carpet.id for carpet in b.carpets()}
    seen_rooms: set[str] = set()
    seen_objects: dict[str, str] = {}
    seen_carpets: dict[str, str] = {}
    seen_ports: dict[tuple[str, int], str] = {}
    for i, room in enumerate(b.rooms):
        at = f"$.rooms[{i}]"
        try:
            check_chunk(room.id, "room id")
        except ValueError as exc:
            fail(f"{at}.id", str(exc))
        if room.id == BUILDING_ROOM:
            fail(f"{at}.id", f"{BUILDING_ROOM!r} is the building's own key chunk: give the room another id")
        if room.id in seen_rooms:
            fail(f"{at}.id", f"duplicate room id {room.id!r}")
        seen_rooms.add(room.id)
        if not room.router_listen:
            fail(f"{at}.router_listen", "a room needs its router's endpoints")
        for obj in room.objects:
            if obj.id in seen_objects:
                fail(f"{at}.objects", f"object {obj.id!r} is listed in room {seen_objects[obj.id]!r} already")
            seen_objects[obj.id] = room.id
        for carpet in room.carpets:
            if carpet.id in seen_carpets:
                fail(f"{at}.carpets", f"carpet {carpet.id!r} lies in room {seen_carpets[carpet.id]!r} already")
            seen_carpets[carpet.id] = room.id
        if room.kqml.enabled:
            port = (room.kqml.host, room.kqml.port)
            if port in seen_ports:
                fail(f"{at}.kqml.port", f"{port[0]}:{port[1]} is room {seen_ports[port]!r}'s KQML port already")
            seen_ports[port] = room.id
        view = msgspec.structs.replace(b.room(room.id), carpets=room.carpets)
        validate_contents(view, fail, at=at, carpet_ids=carpet_ids)
