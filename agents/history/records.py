"""Rows of the history store, built from decoded messages.

Streams: ``object`` (an object's or terminal's poses and events, one sequence
counter per object), ``context`` (the context agent's events), ``floor``
(floor events, source = the floor id). A row is unique on
``(stream, source, object, seq)``; poses on ``(object, seq)``. ``ref`` is
what an event is about besides its object: the zone, the other object, the
facing target, the floor tile or the reader.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from roomsense.protocol.messages import (
    FacingBegan,
    FacingEnded,
    PlayerEntered,
    PlayerLeft,
    Pose,
    ProximityBegan,
    ProximityEnded,
    ReaderDown,
    ReaderUp,
    ZoneEntered,
    ZoneLeft,
)


class PoseRow(NamedTuple):
    object: str
    seq: int
    t_obs: float
    t_arr: float
    x: float
    y: float
    heading: float | None
    sigma_xy: float
    estimator: str
    payload: bytes


class EventRow(NamedTuple):
    stream: str
    source: str
    object: str
    seq: int
    kind: str
    t_obs: float
    t_arr: float
    ref: str | None
    payload: bytes


Row = PoseRow | EventRow


_new_tuple = tuple.__new__


def pose_row(pose: Pose | Any, payload: bytes, arrival: float) -> PoseRow:
    """The row of a pose (a :class:`Pose` or a struct with its fields), made without ``PoseRow``'s slow ``__new__``."""
    p = pose
    values = (p.object, p.seq, p.time, arrival, p.x, p.y, p.heading, p.sigma_xy, p.estimator, payload)
    return _new_tuple(PoseRow, values)


def event_ref(event: Any) -> str | None:
    if isinstance(event, ZoneEntered | ZoneLeft):
        return event.zone
    if isinstance(event, ProximityBegan | ProximityEnded):
        return event.other
    if isinstance(event, FacingBegan | FacingEnded):
        return event.target
    if isinstance(event, PlayerEntered | PlayerLeft):
        return str(event.tile)
    if isinstance(event, ReaderDown | ReaderUp):
        return event.reader
    return None


def event_row(stream: str, source: str, event: Any, payload: bytes, arrival: float) -> EventRow:
    kind = event.__struct_config__.tag
    return EventRow(stream, source, event.object, event.seq, kind, event.time, arrival, event_ref(event), payload)
