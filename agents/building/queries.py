"""Answers to ``<site>/building/context/**`` queries from a :class:`~.state.BuildingState` (docs/queries.md).

Keys (after ``<site>/building/context/``):

* ``objects`` (``room=<room>`` optional) — every object of the building with its room and latest pose;
* ``objects/<id>`` — one object;
* ``rooms`` — ``{room: [object ids]}`` for every room of the building, empty ones too;
* ``rooms/<room>`` — ``{"room": …, "objects": [ids]}``;
* ``where?object=<id>`` — the room and pose of one object;
* ``stats`` — the agent's counters.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from .errors import QueryError
from .state import BuildingState

KEYS = "objects, objects/<id>, rooms, rooms/<room>, where?object=<id>, stats"


def answer(
    state: BuildingState,
    path: list[str],
    params: dict[str, str],
    *,
    now: float | None = None,
    stats: Callable[[], dict[str, Any]] = dict,
) -> Any:
    """The JSON-ready value for a building context key (the chunks after ``context/``); raises :class:`QueryError`."""
    now = time.time() if now is None else now
    match path:
        case ["objects"]:
            in_room = params.get("room")
            if in_room is not None:
                state.in_room(in_room)  # an unknown room is an error, not an empty list
            return state.views(now, room=in_room)
        case ["objects", object_id]:
            return state.view(object_id, now)
        case ["rooms"]:
            return state.by_room()
        case ["rooms", room]:
            return state.in_room(room)
        case ["where"]:
            asked = params.get("object")
            if not asked:
                raise QueryError("parameter object is missing: ask where?object=<id>")
            return state.where(asked)
        case ["stats"]:
            return {
                "objects": len(state),
                "rooms": len(state.rooms),
                "seq": state.seq,
                "late_poses": state.late_poses,
                "strays": state.strays,
                **stats(),
            }
    raise QueryError(f"unknown building context key {'/'.join(path)!r} (known: {KEYS})")
