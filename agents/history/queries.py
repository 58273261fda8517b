"""Answers to ``<prefix>/history/**`` queries, from a backend (the reply shapes are in docs/queries.md).

Keys (after ``<prefix>/history/``) and what they answer:

* ``objects`` — every object with poses: counts, first/last time, last seq;
* ``objects/<id>/trajectory`` — poses in a time range, as rows ``[t, x, y, heading, seq, room]``
  (``format=columns`` for one array per field, ``format=poses`` for the full Pose JSON);
* ``objects/<id>/at?t=`` — the last pose observed at or before ``t``, and its room;
* ``objects/<id>/events`` — the object's events in a range (``type=`` and ``stream=`` filter);
* ``objects/<id>/zones`` — seconds spent in each zone within the range;
* ``zones/<zone>/objects`` — the objects that were in the zone at some time in the range, with intervals;
* ``stats`` — row counts, the store's counters, its spool and its health;
* ``quarantine`` — the latest rows the store could not take, with the reason (``limit``, default 100).

Time ranges come from ``_time=[a..b]`` (Zenoh's syntax) or ``from=``/``to=``; an
absent range means everything (trajectories: the last hour).

Every row knows its room (the room chunk of the key it came under). The queries of one
room read that room's rows (``rooms``); the building's read every row (``rooms=None``), so an
object's trajectory runs on across rooms in the order of its sequence numbers. Zones are per
room: an interval is opened and closed by the events of the zone's own room, an
``object-left-room`` closes the object's intervals in the room it left, and the building's
answers name a zone with its room (``<room>/<zone>``, ``building``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import msgspec

from . import quarantine
from .backends import HistoryBackend, Rooms
from .errors import HistoryQueryError
from .timeparse import TimeRange, parse_instant, range_from_params

MAX_POINTS = 1_000_000
_encoder = msgspec.json.Encoder()
Json = bytes
"""A reply already encoded as JSON."""


def _int(params: dict[str, str], name: str, default: int, *, low: int = 1, high: int = MAX_POINTS) -> int:
    text = params.get(name)
    if text is None:
        return default
    try:
        value = int(text)
    except ValueError:
        raise HistoryQueryError(f"parameter {name}={text!r} is not an integer") from None
    if not low <= value <= high:
        raise HistoryQueryError(f"parameter {name}={value} must be between {low} and {high}")
    return value


def _json_number(value: float) -> float | None:
    return value if math.isfinite(value) else None


class HistoryQueries:
    """Routes a history key (the chunks after ``history/``) with its parameters to a JSON reply."""

    def __init__(
        self,
        backend: HistoryBackend,
        *,
        stats: Callable[[], dict[str, Any]] | None = None,
        rooms: Rooms = None,
        building: bool = False,
        known: frozenset[str] | None = None,
        zones: tuple[str, ...] = (),
    ) -> None:
        self.backend = backend
        self._stats = stats or dict
        self.known = known
        """The deployment's objects and terminals: asked of, they are answered even before their first row
        (``None``: any id); another id with no row is an error that names it."""
        self.zones = zones
        self.rooms = None if rooms is None else tuple(rooms)
        """The rooms whose rows the answers read (``None``: every row)."""
        self.building = building
        """Answers for the building: zones are named ``<room>/<zone>``."""

    def answer(self, path: list[str], params: dict[str, str], now: float | None = None) -> Json:
        """The reply to ``path`` with ``params``; a :class:`HistoryQueryError` says what is wrong with the query."""
        now = time.time() if now is None else now
        if len(path) == 3 and path[0] == "objects":
            self._known_object(path[1])
        match path:
            case ["objects"]:
                return self.objects()
            case ["objects", object_id, "trajectory"]:
                window = range_from_params(params, now, default=TimeRange(now - 3600.0, None))
                return self.trajectory(object_id, window, params.get("format", "rows"), _int(params, "limit", 100_000))
            case ["objects", object_id, "at"]:
                if "t" not in params:
                    raise HistoryQueryError("objects/<id>/at needs t= (Unix seconds, RFC 3339 or now(-1h))")
                return self.pose_at(object_id, parse_instant(params["t"], now))
            case ["objects", object_id, "events"]:
                kinds = tuple(k for k in params.get("type", "").split(",") if k)
                limit = _int(params, "limit", 10_000)
                return self.events(object_id, range_from_params(params, now), kinds, params.get("stream"), limit)
            case ["objects", object_id, "zones"]:
                return self.time_in_zones(object_id, range_from_params(params, now), now)
            case ["zones", zone_id, "objects"]:
                return self.zone_visitors(zone_id, range_from_params(params, now), now, params.get("room"))
            case ["stats"]:
                return self.stats()
            case ["quarantine"]:
                limit = _int(params, "limit", 100, high=quarantine.KEEP)
                return _encoder.encode(quarantine.listing(self.backend.quarantined(limit)))
        raise HistoryQueryError(
            f"unknown history key {'/'.join(path)!r} (known: objects, objects/<id>/trajectory, objects/<id>/at,"
            " objects/<id>/events, objects/<id>/zones, zones/<zone>/objects, stats, quarantine)"
        )

    def _known_object(self, object_id: str) -> None:
        """Refuse an id that is neither the deployment's nor has rows here: a typo gets an error, not empty rows."""
        if self.known is None or object_id in self.known:
            return
        stored = [row[0] for row in self.backend.objects(rooms=self.rooms)]
        if object_id in stored or self.backend.events(object_id, -math.inf, math.inf, limit=1, rooms=self.rooms):
            return  # it has poses, or events (a floor's player has only events)
        ids = sorted(self.known | set(stored))
        shown = ", ".join(ids[:20]) + (f" and {len(ids) - 20} more" if len(ids) > 20 else "")
        raise HistoryQueryError(f"unknown object {object_id!r}: no rows of it here (known: {shown or 'none'})")

    def concrete_paths(self) -> list[list[str]]:
        """Every key answered without parameters, as paths under ``history/`` (what a wildcard get is answered with;
        ``at`` needs ``t=``, so it is asked by name only)."""
        objects = [row[0] for row in self.backend.objects(rooms=self.rooms)]
        paths = [["objects"]]
        for object_id in objects:
            paths += [["objects", object_id, kind] for kind in ("trajectory", "events", "zones")]
        paths += [["zones", zone, "objects"] for zone in self.zones]
        return [*paths, ["stats"]]

    def stats(self) -> Json:
        """Row counts and the store's counters; counts the database cannot give now are ``null``, with why."""
        try:
            counts: dict[str, Any] = self.backend.counts()
        except Exception as exc:  # a database being reopened, or gone: the counters still tell what happens
            counts = {"poses": None, "events": None, "quarantine": None, "counts_error": str(exc)}
        return _encoder.encode({**counts, **self._stats()})

    def objects(self) -> Json:
        rows = self.backend.objects(rooms=self.rooms)
        return _encoder.encode(
            [
                {"object": obj, "poses": count, "first": first, "last": last, "last_seq": seq}
                for obj, count, first, last, seq in rows
            ]
        )

    def trajectory(self, object_id: str, window: TimeRange, fmt: str, limit: int) -> Json:
        start, end = window.bounds()
        head = {"object": object_id, "from": _json_number(start), "to": _json_number(end)}
        if fmt == "poses":
            stored = self.backend.stored_poses(object_id, start, end, limit, rooms=self.rooms)
            return b"[" + b",".join(with_room(payload, room) for payload, room in stored) + b"]"
        rows = self.backend.trajectory(object_id, start, end, limit, rooms=self.rooms)
        if fmt == "rows":
            fields = ["t", "x", "y", "heading", "seq", "room"]
            return _encoder.encode({**head, "count": len(rows), "fields": fields, "rows": rows})
        if fmt == "columns":
            t, x, y, heading, seq, room = zip(*rows, strict=True) if rows else ((), (), (), (), (), ())
            columns = {"t": t, "x": x, "y": y, "heading": heading, "seq": seq, "room": room}
            return _encoder.encode({**head, "count": len(rows), **columns})
        raise HistoryQueryError(f"parameter format={fmt!r} must be rows, columns or poses")

    def pose_at(self, object_id: str, t: float) -> Json:
        found = self.backend.located_at(object_id, t, rooms=self.rooms)
        if found is None:
            return b'{"t":' + _encoder.encode(t) + b',"room":null,"pose":null}'
        payload, room = found
        return (
            b'{"t":'
            + _encoder.encode(t)
            + b',"room":'
            + _encoder.encode(room)
            + b',"pose":'
            + with_room(payload, room)
            + b"}"
        )

    def events(self, object_id: str, window: TimeRange, kinds: tuple[str, ...], stream: str | None, limit: int) -> Json:
        start, end = window.bounds()
        stored = self.backend.events(object_id, start, end, kinds=kinds, stream=stream, limit=limit, rooms=self.rooms)
        return b"[" + b",".join(event_with_room(payload, room) for payload, room in stored) + b"]"

    def _intervals(
        self,
        window: TimeRange,
        now: float,
        *,
        zone: str | None = None,
        object_id: str | None = None,
        rooms: Rooms = None,
    ) -> dict[tuple[str, str, str], list[tuple[float, float]]]:
        """(object, room, zone) → the [enter, leave] intervals overlapping the window, clipped to it.

        Each room's context tells of its own zones: an ``object-lost`` or ``object-left-room`` closes the object's
        intervals in the room whose context said it, and only there.
        """
        start, end = window.bounds()
        until = min(end, now)
        open_since: dict[tuple[str, str, str], float] = {}
        done: dict[tuple[str, str, str], list[tuple[float, float]]] = {}

        def close(key: tuple[str, str, str], t: float) -> None:
            entered = open_since.pop(key)
            lo, hi = max(entered, start), min(t, until)
            if hi >= lo:
                done.setdefault(key, []).append((lo, hi))

        for obj, kind, ref, t, room in self.backend.interval_events(
            end, zone=zone, object_id=object_id, rooms=self.rooms if rooms is None else rooms
        ):
            if kind == "zone-entered" and ref is not None:
                open_since.setdefault((obj, room, ref), t)
            elif kind == "zone-left" and (obj, room, ref) in open_since:
                close((obj, room, ref or ""), t)
            elif kind in ("object-lost", "object-left-room"):
                for key in [key for key in open_since if key[0] == obj and key[1] == room]:
                    close(key, t)
        for key in list(open_since):
            close(key, until)
        return done

    def _zone_name(self, room: str, zone: str) -> str:
        return f"{room}/{zone}" if self.building and room else zone

    def time_in_zones(self, object_id: str, window: TimeRange, now: float) -> Json:
        intervals = self._intervals(window, now, object_id=object_id)
        zones: dict[str, dict[str, Any]] = {}
        for (_, room, zone), spans in sorted(intervals.items(), key=lambda item: (item[0][1], item[0][2])):
            entry = zones.setdefault(self._zone_name(room, zone), {"seconds": 0.0, "intervals": [], "room": room})
            entry["intervals"].extend(spans)
            entry["seconds"] += sum(hi - lo for lo, hi in spans)
        start, end = window.bounds()
        return _encoder.encode(
            {"object": object_id, "from": _json_number(start), "to": _json_number(end), "zones": zones}
        )

    def zone_visitors(self, zone_id: str, window: TimeRange, now: float, room: str | None = None) -> Json:
        """The zone's visitors; in the building's answers the zone of every room that has one of that id, or of
        ``room`` only."""
        if room is not None and self.rooms is not None and room not in self.rooms:
            raise HistoryQueryError(f"parameter room={room!r}: this history answers for {', '.join(self.rooms)} only")
        intervals = self._intervals(window, now, zone=zone_id, rooms=None if room is None else (room,))
        visitors: dict[str, dict[str, Any]] = {}
        for (obj, in_room, zone), spans in sorted(intervals.items()):
            if zone != zone_id:
                continue
            entry = visitors.setdefault(obj, {"seconds": 0.0, "intervals": [], "rooms": []})
            entry["intervals"] = sorted([*entry["intervals"], *spans])
            entry["seconds"] += sum(hi - lo for lo, hi in spans)
            if in_room not in entry["rooms"]:
                entry["rooms"].append(in_room)
        start, end = window.bounds()
        head = {"zone": zone_id, "from": _json_number(start), "to": _json_number(end)}
        return _encoder.encode({**head, "objects": visitors})


_ROOM_FIELD = b',"room":'
_NO_ROOM = b',"room":""'


def with_room(payload: bytes, room: str) -> bytes:
    """A stored pose's JSON naming its row's room: its ``room`` field filled in when empty, added when absent (an
    agent older than the field); old readers ignore it."""
    if not room or not payload.endswith(b"}"):
        return payload
    if _NO_ROOM in payload:
        return payload.replace(_NO_ROOM, _ROOM_FIELD + _encoder.encode(room), 1)
    if _ROOM_FIELD in payload:
        return payload
    return payload[:-1] + _ROOM_FIELD + _encoder.encode(room) + b"}"


def event_with_room(payload: bytes, room: str) -> bytes:
    """A stored event's JSON with its row's room as its own ``room`` field, unless it names one itself."""
    if not room:
        return payload
    try:
        event = msgspec.json.decode(payload)
    except msgspec.DecodeError:
        return payload
    if not isinstance(event, dict) or event.get("room"):
        return payload
    event["room"] = room
    return _encoder.encode(event)
