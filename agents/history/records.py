"""Rows of the history store, built from decoded messages.

Streams: ``object`` (an object's or terminal's poses and events, one sequence
counter per object), ``context`` (the context agent's events), ``floor``
(floor events, source = the floor id). Every row knows its ``room``: the room
chunk of the key it was published under (``""`` for rows stored before rooms
were recorded). An object's rows are unique on ``(object, seq)`` whichever room
they came from (its numbering runs on across rooms); context and floor events on
``(stream, room, source, object, seq)`` (each room's context agent and floors
count on their own). ``ref`` is what an event is about besides its object: the
zone, the other object, the facing target, the floor tile or the reader.

:func:`row_problem` says why a row cannot be stored (the same rule for every
backend): the store sets such a row aside in its quarantine instead of letting
it fail the batch it came in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple, cast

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
    room: str = ""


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
    room: str = ""


Row = PoseRow | EventRow


_new_tuple = tuple.__new__


def pose_row(pose: Pose | Any, payload: bytes, arrival: float, room: str = "") -> PoseRow:
    """The row of a pose (a :class:`Pose` or a struct with its fields), made without ``PoseRow``'s slow ``__new__``."""
    p = pose
    values = (p.object, p.seq, p.time, arrival, p.x, p.y, p.heading, p.sigma_xy, p.estimator, payload, room)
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


def event_row(stream: str, source: str, event: Any, payload: bytes, arrival: float, room: str = "") -> EventRow:
    kind = event.__struct_config__.tag
    return EventRow(stream, source, event.object, event.seq, kind, event.time, arrival, event_ref(event), payload, room)


def message_room(message: Any) -> str:
    """The room a pose or an event names itself: a pose's ``room``, or that of the pose an event carries ("")."""
    room = getattr(message, "room", None)
    if isinstance(room, str):
        return room
    inner = getattr(message, "pose", None) or getattr(message, "last", None)
    room = getattr(inner, "room", "")
    return room if isinstance(room, str) else ""


INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
"""The range of a stored integer (SQLite's INTEGER, PostgreSQL's BIGINT)."""


def screen(rows: Sequence[object]) -> tuple[list[Row], list[tuple[object, str]]]:
    """The rows that can be stored, and ``(row, why)`` of those that cannot (:func:`row_problem`), in batch order.

    A pose row of the usual kind passes a quicker test first, inline (a batch is thousands of rows); every
    other row, and one that fails the quick test, is judged by :func:`row_problem`.
    """
    flagged: list[object] = []
    batch: Sequence[Any] = rows
    for row in batch:
        if type(row) is PoseRow:
            object_id, seq, t_obs, t_arr, x, y, heading, sigma_xy, estimator, payload, room = row
            # Stricter than row_problem: floats only (a NaN or an infinity makes the sum's product with 0 NaN).
            if (
                type(seq) is int
                and INT64_MIN <= seq <= INT64_MAX
                and type(payload) is bytes
                and type(object_id) is str
                and type(estimator) is str
                and type(t_obs) is float
                and type(t_arr) is float
                and type(x) is float
                and type(y) is float
                and type(sigma_xy) is float
                and (t_obs + t_arr + x + y + sigma_xy) * 0.0 == 0.0
                and (heading is None or (type(heading) is float and heading * 0.0 == 0.0))
                and object_id
                and object_id.isascii()
                and estimator.isascii()
                and type(room) is str
                and room.isascii()
                and "\x00" not in object_id
                and "\x00" not in estimator
                and "\x00" not in room
            ):
                continue
        flagged.append(row)
    if not flagged:
        return cast(list[Row], list(rows)), []
    suspects = {id(row) for row in flagged}
    good: list[Row] = []
    refused: list[tuple[object, str]] = []
    for row in rows:
        problem = row_problem(row) if id(row) in suspects else None
        if problem is None:
            good.append(cast(Row, row))
        else:
            refused.append((row, problem))
    return good, refused


def row_problem(row: object) -> str | None:
    """Why ``row`` cannot be stored, or ``None`` when it can: the one rule for every backend."""
    kind = type(row)
    if kind is PoseRow:
        return _pose_problem(cast(PoseRow, row))
    if kind is EventRow:
        stream, source, object_id, seq, event_kind, t_obs, t_arr, ref, payload, room = cast(EventRow, row)
        problem = _int_problem("seq", seq) or _number_problem("t_obs", t_obs) or _number_problem("t_arr", t_arr)
        for name, value in (("stream", stream), ("source", source), ("object", object_id), ("kind", event_kind)):
            problem = problem or _text_problem(name, value, empty=False)
        if ref is not None:
            problem = problem or _text_problem("ref", ref)
        return problem or _text_problem("room", room) or _payload_problem(payload)
    return f"not a history row: {kind.__name__}"


def _encodes(text: str) -> bool:
    try:
        text.encode()
    except UnicodeEncodeError:
        return False
    return True


def _pose_problem(row: PoseRow) -> str | None:
    """The slow path of :func:`row_problem`: which field is wrong (integers for floats and non-ASCII text pass)."""
    object_id, seq, t_obs, t_arr, x, y, heading, sigma_xy, estimator, payload, room = row
    problem = _int_problem("seq", seq) or _text_problem("object", object_id, empty=False)
    for name, value in (("t_obs", t_obs), ("t_arr", t_arr), ("x", x), ("y", y), ("sigma_xy", sigma_xy)):
        problem = problem or _number_problem(name, value)
    if heading is not None:
        problem = problem or _number_problem("heading", heading)
    return problem or _text_problem("estimator", estimator) or _text_problem("room", room) or _payload_problem(payload)


def _int_problem(name: str, value: object) -> str | None:
    if type(value) is not int:
        return f"{name} is {_shown(value)} ({type(value).__name__}), not an integer"
    if not INT64_MIN <= value <= INT64_MAX:
        return f"{name} {value} is outside the 64-bit integer range a database stores"
    return None


def _number_problem(name: str, value: object) -> str | None:
    if type(value) is not float and type(value) is not int:
        return f"{name} is {_shown(value)} ({type(value).__name__}), not a number"
    if not math.isfinite(value):
        return f"{name} is {value}, not a finite number"
    return None


def _text_problem(name: str, value: object, *, empty: bool = True) -> str | None:
    if type(value) is not str:
        return f"{name} is {_shown(value)} ({type(value).__name__}), not a string"
    if not empty and not value:
        return f"{name} is empty"
    if "\x00" in value:
        return f"{name} holds a NUL character"
    if not (value.isascii() or _encodes(value)):
        return f"{name} is not valid Unicode text (a lone surrogate)"
    return None


def _payload_problem(payload: object) -> str | None:
    if type(payload) is not bytes:
        return f"payload is {type(payload).__name__}, not bytes"
    return None


def _shown(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"
