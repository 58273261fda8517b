"""Answers to ``<prefix>/context/**`` queries from a :class:`~.state.ContextState` (shapes in docs/queries.md).

Keys (after ``<prefix>/context/``):

* ``objects`` (``kind=object|terminal``) — every tracked object;
* ``objects/<id>`` — one object;
* ``zones`` — zone → the objects inside; ``zones/<zone>`` — one zone;
* ``nearest?x=&y=&k=`` or ``nearest?object=&k=`` — the k nearest objects;
* ``near`` — pairs in proximity; ``facing`` — facing relations;
* ``tiles`` — occupied floor tiles; ``terminals`` — terminals' locations;
* ``stats`` — the agent's counters.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from .errors import QueryError
from .state import ContextState

KEYS = "objects, objects/<id>, zones, zones/<zone>, nearest, near, facing, tiles, terminals, stats, sources/<id>"


def concrete_keys(state: ContextState) -> list[list[str]]:
    """Every key answered without parameters, as paths under ``context/``: what a wildcard get is answered with
    (``nearest`` needs a point or an object, so it is asked by name only)."""
    zones = state.zones_of()
    return [
        ["objects"],
        *(["objects", object_id] for object_id in state.object_ids()),
        ["zones"],
        *(["zones", zone_id] for zone_id in sorted(zones)),
        ["near"],
        ["facing"],
        ["tiles"],
        ["terminals"],
        ["stats"],
    ]


def _float(params: dict[str, str], name: str) -> float:
    text = params.get(name)
    if text is None:
        raise QueryError(f"parameter {name} is missing")
    try:
        value = float(text)
    except ValueError:
        raise QueryError(f"parameter {name}={text!r} is not a number") from None
    if not math.isfinite(value):
        raise QueryError(f"parameter {name}={text!r} is not finite")
    return value


def _k(params: dict[str, str]) -> int:
    text = params.get("k", "1")
    try:
        k = int(text)
    except ValueError:
        raise QueryError(f"parameter k={text!r} is not an integer") from None
    if not 1 <= k <= 10_000:
        raise QueryError(f"parameter k={k} must be between 1 and 10000")
    return k


def answer(
    state: ContextState,
    path: list[str],
    params: dict[str, str],
    *,
    now: float | None = None,
    stats: Callable[[], dict[str, Any]] = dict,
) -> Any:
    """The JSON-ready value for a context key (the chunks after ``context/``); raises :class:`QueryError`."""
    now = time.time() if now is None else now
    match path:
        case ["objects"]:
            kind = params.get("kind")
            if kind not in (None, "object", "terminal"):
                raise QueryError(f"parameter kind={kind!r} must be object or terminal")
            return state.views(now, kind=kind)
        case ["objects", object_id]:
            return state.view(object_id, now)
        case ["zones"]:
            return state.zones_of()
        case ["zones", zone_id]:
            return {"zone": zone_id, "objects": state.in_zone(zone_id)}
        case ["nearest"]:
            k = _k(params)
            if "object" in params:
                found = state.nearest_to(params["object"], k)
            else:
                found = state.nearest(_float(params, "x"), _float(params, "y"), k)
            return [{"object": object_id, "distance": distance} for object_id, distance in found]
        case ["near"]:
            return [{"a": a, "b": b, "distance": d} for a, b, d in state.near_pairs()]
        case ["facing"]:
            return [{"object": o, "target": t, "kind": k} for o, t, k in state.facing_pairs()]
        case ["tiles"]:
            return state.tiles_view()
        case ["terminals"]:
            return state.views(now, kind="terminal")
        case ["stats"]:
            return {"objects": len(state), "seq": state.seq, "stale_poses": state.stale_poses, **stats()}
    raise QueryError(f"unknown context key {'/'.join(path)!r} (known: {KEYS})")
