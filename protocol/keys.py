"""The key-expression scheme: ``<site>/<room>/…`` then a fixed order.

================================  =========================================
``<prefix>/objects/<id>/pose``     :class:`~.messages.Pose` samples
``<prefix>/objects/<id>/events``   :data:`~.messages.ObjectEvent` samples
``<prefix>/objects/<id>/state``    queryable: latest pose and recent events
``<prefix>/context/events``        :data:`~.messages.ContextEvent` samples
``<prefix>/context/**``            queryable: current state
``<prefix>/history/**``            queryable: time ranges
``<prefix>/floor/<floor>/…``       floor occupancy and events
``<prefix>/location/…``            terminals' tag lists and estimates
``<prefix>/agents/<kind>/<id>``    liveliness tokens
================================  =========================================

A building's agents that see every room (one history store for the building, the building's context)
use site-wide keys: :meth:`Keys.site_wide` makes the prefix ``<site>/*``, so every key it builds matches
every room, and :meth:`Keys.relative`, :meth:`Keys.object_stream` and :meth:`Keys.room_of` read the room
of a concrete key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from .errors import KeyExprError

_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_chunk(value: str, what: str) -> str:
    """Validate one key chunk (no ``/``, ``*``, ``$``, ``?``, ``#`` or spaces)."""
    if not value or not _CHUNK.match(value):
        raise KeyExprError(f"{what} {value!r} is not a valid key chunk (letters, digits, '_', '-', '.')")
    return value


@dataclass(frozen=True, slots=True)
class Keys:
    """Key builders for one deployment prefix (``<site>/<room>``, or ``<site>/*`` for every room of a site)."""

    prefix: str
    _objects_head: str = field(init=False, repr=False, compare=False)
    _site_head: str = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        parts = self.prefix.split("/")
        if len(parts) != 2:
            raise KeyExprError(f"prefix {self.prefix!r} must be '<site>/<room>'")
        check_chunk(parts[0], "site")
        if parts[1] != "*":
            check_chunk(parts[1], "room")
        object.__setattr__(self, "_objects_head", f"{self.prefix}/objects/")
        object.__setattr__(self, "_site_head", f"{parts[0]}/")

    @classmethod
    def of(cls, site: str, room: str) -> Keys:
        return cls(f"{site}/{room}")

    @classmethod
    def site_wide(cls, site: str) -> Keys:
        """Keys that match every room of ``site`` (``<site>/*/…``)."""
        return cls(f"{site}/*")

    @property
    def site_wide_scope(self) -> bool:
        """Whether these keys match every room (``<site>/*``) rather than one."""
        return self.prefix.endswith("/*")

    def room_of(self, key: str) -> str | None:
        """The room chunk of a concrete key of this site (``lab/hall/objects/x/pose`` → ``hall``), or ``None``."""
        if not key.startswith(self._site_head):
            return None
        room, sep, _ = key[len(self._site_head) :].partition("/")
        if not sep or not room or (not self.site_wide_scope and f"{self._site_head}{room}" != self.prefix):
            return None
        return room

    # objects
    def object_pose(self, object_id: str = "*") -> str:
        return f"{self.prefix}/objects/{_id(object_id, 'object id')}/pose"

    def object_events(self, object_id: str = "*") -> str:
        return f"{self.prefix}/objects/{_id(object_id, 'object id')}/events"

    def object_state(self, object_id: str = "*") -> str:
        return f"{self.prefix}/objects/{_id(object_id, 'object id')}/state"

    # context
    def context_events(self) -> str:
        return f"{self.prefix}/context/events"

    def context_queryable(self) -> str:
        return f"{self.prefix}/context/**"

    # history
    def history(self, *path: str) -> str:
        return "/".join((f"{self.prefix}/history", *path))

    def history_queryable(self) -> str:
        return f"{self.prefix}/history/**"

    # floor
    def floor(self, floor_id: str, *path: str) -> str:
        return "/".join((f"{self.prefix}/floor/{_id(floor_id, 'floor id')}", *path))

    def floor_events(self, floor_id: str = "*") -> str:
        return self.floor(floor_id, "events")

    def floor_occupancy(self, floor_id: str = "*") -> str:
        return self.floor(floor_id, "occupancy")

    # location
    def location(self, *path: str) -> str:
        return "/".join((f"{self.prefix}/location", *path))

    # liveliness
    def agent(self, kind: str = "*", agent_id: str = "*") -> str:
        return f"{self.prefix}/agents/{_id(kind, 'agent kind')}/{_id(agent_id, 'agent id')}"

    def agents_all(self) -> str:
        return f"{self.prefix}/agents/**"

    # parsing
    def relative(self, key: str) -> list[str]:
        """The chunks of ``key`` after the prefix (after ``<site>/<room>`` for site-wide keys); raises if ``key``
        is not under it."""
        if self.site_wide_scope:
            room = self.room_of(key)
            if room is None:
                raise KeyExprError(f"key {key!r} is not under prefix {self.prefix!r}")
            return key[len(self._site_head) + len(room) + 1 :].split("/")
        head = self.prefix + "/"
        if not key.startswith(head):
            raise KeyExprError(f"key {key!r} is not under prefix {self.prefix!r}")
        return key[len(head) :].split("/")

    def object_stream(self, key: str) -> tuple[str, str] | None:
        """``<prefix>/objects/<id>/<stream>`` → ``(id, stream)``, or ``None`` for any other key.

        The ingest paths' test, made for speed: one prefix comparison and one split, no exception.
        """
        head = self._objects_head
        if key.startswith(head):
            rest = key[len(head) :]
        elif self.site_wide_scope and key.startswith(self._site_head):
            room, _, rest = key[len(self._site_head) :].partition("/")
            if not room or not rest.startswith("objects/"):
                return None
            rest = rest[len("objects/") :]
        else:
            return None
        object_id, sep, stream = rest.partition("/")
        if not sep or not object_id or not stream or "/" in stream:
            return None
        return object_id, stream

    def parse_agent_key(self, key: str) -> tuple[str, str]:
        """``<prefix>/agents/<kind>/<id>`` → ``(kind, id)``."""
        parts = self.relative(key)
        if len(parts) != 3 or parts[0] != "agents":
            raise KeyExprError(f"key {key!r} is not '<prefix>/agents/<kind>/<id>'")
        return parts[1], parts[2]


def _id(value: str, what: str) -> str:
    return value if value in ("*", "**") else check_chunk(value, what)
