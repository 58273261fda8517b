"""Message schemas: every payload that crosses a wire.

All messages are frozen msgspec Structs tagged by a ``type`` field with an
explicit value (never the class name), so a payload names its own schema and
the Python class can be renamed without breaking the wire. Each stream carries
one tagged union (see :data:`ObjectEvent`, :data:`ContextEvent`,
:data:`FloorEvent`; :data:`AnyMessage` decodes every message). New fields are
only ever added with defaults, so older readers keep decoding newer payloads
and the other way round.

Poses, scans and events start with ``object``, ``seq`` and ``time``, declared
once in :class:`Sequenced`; events end with ``hlc``, declared once in
:class:`Stamped`. On the wire an event is ``type``, the shared fields, its own
fields, then ``hlc``; ``tests/protocol/test_protocol_doc.py`` pins the
documented examples byte for byte.

Times are Unix seconds (float, UTC) taken from the publishing session's Zenoh
HLC timestamp; ``hlc`` carries that timestamp's full string form
(``"<ntp64>/<zenoh id>"``), which orders events from one source totally.
Lengths are centimetres, angles degrees, counter-clockwise from the room's x axis.

The fields of what a receiver validates (poses, object, context and floor events,
occupancy) carry decode-time constraints (:data:`Seq`, :data:`Coordinate`, the
bounded strings and lists below): a payload outside them fails to decode, in
msgspec's C code, naming the field (``Expected `int` >= 0 - at `$.seq```). They
change nothing on the wire; the checks that need the deployment or a clock are
:mod:`roomsense.protocol.validation`'s.
"""

from __future__ import annotations

from typing import Annotated, get_args

import msgspec

# ---------------------------------------------------------------- limits a payload must keep

SEQ_MAX = 2**63 - 1
"""The largest sequence number (SQLite's and PostgreSQL's signed 64-bit integer)."""
COORDINATE_MAX_CM = 1e9
"""No finite room is larger; the deployment's own bounds are checked by the validation."""
TIME_MAX_S = 1e11
"""Unix seconds (the year 5138): a finite time; the receiver's clock bounds it further."""
SIGMA_MAX = 1e9
NAME_MAX = 128
"""Ids, zones, readers, targets, floors and rooms: key chunks and names, at most this many characters."""
LIST_MAX = 64
"""Readers of a pose, quality flags."""
FLAG_MAX = 128
"""One quality flag (``rejected:<reader>``, ``told-by:<agent>``)."""
ESTIMATOR_MAX = 32
HLC_MAX = 64
"""``<ntp64>/<zenoh id>``: at most 20 digits, a slash and 32 hex digits."""
TEXT_MAX = 2048
"""Free text for people (a reader-down's reason)."""
TILES_MAX = 65_536

Seq = Annotated[int, msgspec.Meta(ge=0, le=SEQ_MAX)]
Time = Annotated[float, msgspec.Meta(ge=0.0, le=TIME_MAX_S)]
Coordinate = Annotated[float, msgspec.Meta(ge=-COORDINATE_MAX_CM, le=COORDINATE_MAX_CM)]
Heading = Annotated[float, msgspec.Meta(ge=0.0, le=360.0)]
"""``[0, 360]``: 360 is 0 (what floating point's ``% 360`` makes of a tiny negative angle)."""
Sigma = Annotated[float, msgspec.Meta(ge=0.0, le=SIGMA_MAX)]
Distance = Annotated[float, msgspec.Meta(ge=0.0, le=COORDINATE_MAX_CM)]
Name = Annotated[str, msgspec.Meta(max_length=NAME_MAX)]
Id = Annotated[str, msgspec.Meta(min_length=1, max_length=NAME_MAX)]
Hlc = Annotated[str, msgspec.Meta(max_length=HLC_MAX)]
Readers = Annotated[tuple[Name, ...], msgspec.Meta(max_length=LIST_MAX)]
Flags = Annotated[tuple[Annotated[str, msgspec.Meta(max_length=FLAG_MAX)], ...], msgspec.Meta(max_length=LIST_MAX)]
Estimator = Annotated[str, msgspec.Meta(max_length=ESTIMATOR_MAX)]
Text = Annotated[str, msgspec.Meta(max_length=TEXT_MAX)]
Tile = Annotated[int, msgspec.Meta(ge=0, le=2**31 - 1)]
Count = Annotated[int, msgspec.Meta(ge=0, le=SEQ_MAX)]

# ---------------------------------------------------------------- shared fields


class Sequenced(msgspec.Struct, frozen=True):
    """The fields every message about one object starts with.

    ``object`` is the subject (an object, a player); ``seq`` counts the publisher's messages about it
    (for context events: the context agent's own events); ``time`` is when it happened.
    """

    object: Id
    seq: Seq
    time: Time


class Stamped(Sequenced, frozen=True, kw_only=True):
    """A :class:`Sequenced` message that carries its publisher's HLC timestamp as ``hlc``.

    ``hlc`` is keyword-only, which msgspec places after every other field: on the wire it comes
    last, after the fields of each event.
    """

    hlc: Hlc = ""


# ---------------------------------------------------------------- reads


class CarpetCell(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """A tag's place on a carpet: pad (m, n) and cell (x, y), all 1-based, as stored in the tag."""

    m: int
    n: int
    x: int
    y: int
    carpet: str = ""


class TagRead(msgspec.Struct, frozen=True, tag="tag-read", tag_field="type"):
    """One reader's answer in one read cycle: the tag it saw (a carpet cell, a raw UID or both)."""

    reader: str
    time: float
    cell: CarpetCell | None = None
    uid: str | None = None
    rss: float | None = None


class Scan(Sequenced, frozen=True, tag="scan", tag_field="type"):
    """One read cycle of an object's readers; readers that answered nothing are absent from ``reads``."""

    reads: tuple[TagRead, ...] = ()
    failed: tuple[str, ...] = ()


# ---------------------------------------------------------------- poses


class Pose(Sequenced, frozen=True, tag="pose", tag_field="type"):
    """An object's position and heading in the room frame, with its uncertainty.

    ``heading`` is ``None`` when it cannot be known (a single reader answered).
    ``quality`` holds flags such as ``"untagged-cell"``, ``"single-reader"``,
    ``"rejected:R3"``.
    """

    x: Coordinate
    y: Coordinate
    heading: Heading | None
    sigma_xy: Sigma
    sigma_heading: Sigma | None
    readers: Readers
    estimator: Estimator
    hlc: Hlc = ""
    quality: Flags = ()
    room: Name = ""
    """The room the pose was made in (the room of the carpet its reads lie on); empty in older samples."""


# ---------------------------------------------------------------- object events


class ObjectAppeared(Stamped, frozen=True, tag="object-appeared", tag_field="type"):
    """The object's first fix since its agent started (or since it was lifted)."""

    pose: Pose


class ObjectMoved(Stamped, frozen=True, tag="object-moved", tag_field="type"):
    """The pose changed beyond the agent's movement threshold."""

    pose: Pose
    distance: Distance = 0.0
    turn: Annotated[float, msgspec.Meta(ge=-360.0, le=360.0)] = 0.0


class ObjectPlaced(Stamped, frozen=True, tag="object-placed", tag_field="type"):
    """The object settled: its pose has been stable for the configured time."""

    pose: Pose


class ObjectLifted(Stamped, frozen=True, tag="object-lifted", tag_field="type"):
    """No reader reads a tag any more: the object is being carried. ``last`` is its last pose."""

    last: Pose | None = None


class ReaderDown(Stamped, frozen=True, tag="reader-down", tag_field="type"):
    """A reader failed (port error, timeouts); the agent goes on with the others."""

    reader: Name
    reason: Text = ""


class ReaderUp(Stamped, frozen=True, tag="reader-up", tag_field="type"):
    """A reader that was down answers again."""

    reader: Name


class ObjectLeaving(Stamped, frozen=True, tag="object-leaving", tag_field="type"):
    """The object is on a carpet of room ``to_room``: its agent's last message in this room.

    Published on the room it leaves, before the agent speaks under ``to_room``'s prefix; the
    room's context lets the object go without an ``ObjectLost``.
    """

    to_room: Id


class ObjectEntering(Stamped, frozen=True, tag="object-entering", tag_field="type"):
    """The agent's first message in a room it came into from ``from_room``; its first pose there follows."""

    from_room: Id


ObjectEvent = (
    ObjectAppeared | ObjectMoved | ObjectPlaced | ObjectLifted | ReaderDown | ReaderUp | ObjectLeaving | ObjectEntering
)
"""The union carried on ``<prefix>/objects/<id>/events``."""

# ---------------------------------------------------------------- context events
# Derived by the context-management agent; ``seq`` counts the context agent's own
# events, ``object`` is the subject.


class ZoneEntered(Stamped, frozen=True, tag="zone-entered", tag_field="type"):
    zone: Name


class ZoneLeft(Stamped, frozen=True, tag="zone-left", tag_field="type"):
    zone: Name


class ProximityBegan(Stamped, frozen=True, tag="proximity-began", tag_field="type"):
    other: Name
    distance: Distance


class ProximityEnded(Stamped, frozen=True, tag="proximity-ended", tag_field="type"):
    other: Name
    distance: Distance


class FacingBegan(Stamped, frozen=True, tag="facing-began", tag_field="type"):
    """``object``'s front points at ``target`` (an object or a zone, see ``target_kind``)."""

    target: Name
    target_kind: Name = "object"


class FacingEnded(Stamped, frozen=True, tag="facing-ended", tag_field="type"):
    target: Name
    target_kind: Name = "object"


class ObjectLost(Stamped, frozen=True, tag="object-lost", tag_field="type"):
    """The object's agent is gone (its liveliness token disappeared)."""


class ObjectLeftRoom(Stamped, frozen=True, tag="object-left-room", tag_field="type"):
    """The object went from this room to ``to_room`` (its agent said so): it is no longer this room's."""

    to_room: Id


class ObjectEnteredRoom(Stamped, frozen=True, tag="object-entered-room", tag_field="type"):
    """The object came into this room from ``from_room``; ``pose`` is its first pose here."""

    from_room: Id
    pose: Pose | None = None


ContextEvent = (
    ZoneEntered
    | ZoneLeft
    | ProximityBegan
    | ProximityEnded
    | FacingBegan
    | FacingEnded
    | ObjectLost
    | ObjectLeftRoom
    | ObjectEnteredRoom
)
"""The union carried on ``<prefix>/context/events``."""

# ---------------------------------------------------------------- building events
# Derived by the building context agent on ``<site>/building/context/events``; ``seq`` counts its own events.


class ObjectChangedRoom(Stamped, frozen=True, tag="object-changed-room", tag_field="type"):
    """``object`` is in ``room`` now, after ``from_room``: its agent handed it over (its token and poses there).

    ``seq`` counts the building context agent's own events (from its start time in ms); ``time`` is when it
    decided, on its session's clock.
    """

    from_room: Id
    room: Id


BuildingEvent = ObjectChangedRoom
"""The union carried on ``<site>/building/context/events``."""

# ---------------------------------------------------------------- floor events


class PlayerEntered(Stamped, frozen=True, tag="player-entered", tag_field="type"):
    """A player's tag was read on a floor tile. ``object`` is the player id."""

    floor: Name
    tile: Tile
    tag: Name


class PlayerLeft(Stamped, frozen=True, tag="player-left", tag_field="type"):
    floor: Name
    tile: Tile
    tag: Name


FloorEvent = PlayerEntered | PlayerLeft
"""The union carried on ``<prefix>/floor/<floor>/events``."""


class TileOccupancy(msgspec.Struct, frozen=True):
    tile: Tile
    player: Name
    tag: Name


class Occupancy(msgspec.Struct, frozen=True, tag="occupancy", tag_field="type"):
    """The floor's state after one scan cycle (``<prefix>/floor/<floor>/occupancy``)."""

    floor: Name
    seq: Seq
    time: Time
    tiles: Annotated[tuple[TileOccupancy, ...], msgspec.Meta(max_length=TILES_MAX)] = ()
    cycle_ms: Annotated[float, msgspec.Meta(ge=0.0, le=TIME_MAX_S)] = 0.0
    errors: Count = 0
    hlc: Hlc = ""


# ---------------------------------------------------------------- terminals over tag grids


class DetectedTag(msgspec.Struct, frozen=True):
    tag: str
    rss: float | None = None


class TagList(msgspec.Struct, frozen=True, tag="tag-list", tag_field="type"):
    """What a terminal's reader detected in one scan (the location server's input)."""

    terminal: str
    seq: int
    time: float
    tags: tuple[DetectedTag, ...] = ()
    hlc: str = ""


class LocationEstimate(msgspec.Struct, frozen=True, tag="location-estimate", tag_field="type"):
    """The location server's answer to a TagList. ``error_estimate`` is in cm."""

    terminal: str
    seq: int
    time: float
    x: float
    y: float
    algorithm: str
    tags_used: tuple[str, ...] = ()
    error_estimate: float | None = None
    hlc: str = ""
    quality: tuple[str, ...] = ()
    """Flags such as ``"fallback:wa"`` (multilateration fell back) or ``"unknown-tags:2"``."""


AnyMessage = (
    TagRead
    | Scan
    | Pose
    | ObjectEvent
    | ContextEvent
    | BuildingEvent
    | FloorEvent
    | Occupancy
    | TagList
    | LocationEstimate
)
"""Every message: each is tagged by ``type``, so this one union decodes any roomsense payload."""

SCHEMAS: dict[type, str] = {cls: cls.__struct_config__.tag for cls in get_args(AnyMessage)}
"""Schema name of every message class: its tag value, used in the Zenoh encoding."""
