"""Answers to ``<prefix>/history/**`` queries, from a backend (the reply shapes are in docs/queries.md).

Keys (after ``<prefix>/history/``) and what they answer:

* ``objects`` — every object with poses: counts, first/last time, last seq;
* ``objects/<id>/trajectory`` — poses in a time range, as rows ``[t, x, y, heading, seq]``
  (``format=columns`` for one array per field, ``format=poses`` for the full Pose JSON);
* ``objects/<id>/at?t=`` — the last pose observed at or before ``t``;
* ``objects/<id>/events`` — the object's events in a range (``type=`` and ``stream=`` filter);
* ``objects/<id>/zones`` — seconds spent in each zone within the range;
* ``zones/<zone>/objects`` — the objects that were in the zone at some time in the range, with intervals;
* ``stats`` — row counts, the store's counters, its spool and its health;
* ``quarantine`` — the latest rows the store could not take, with the reason (``limit``, default 100).

Time ranges come from ``_time=[a..b]`` (Zenoh's syntax) or ``from=``/``to=``; an
absent range means everything (trajectories: the last hour).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import msgspec

from . import quarantine
from .backends import HistoryBackend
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

    def __init__(self, backend: HistoryBackend, *, stats: Callable[[], dict[str, Any]] | None = None) -> None:
        self.backend = backend
        self._stats = stats or dict

    def answer(self, path: list[str], params: dict[str, str], now: float | None = None) -> Json:
        """The reply to ``path`` with ``params``; a :class:`HistoryQueryError` says what is wrong with the query."""
        now = time.time() if now is None else now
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
                return self.zone_visitors(zone_id, range_from_params(params, now), now)
            case ["stats"]:
                return self.stats()
            case ["quarantine"]:
                limit = _int(params, "limit", 100, high=quarantine.KEEP)
                return _encoder.encode(quarantine.listing(self.backend.quarantined(limit)))
        raise HistoryQueryError(
            f"unknown history key {'/'.join(path)!r} (known: objects, objects/<id>/trajectory, objects/<id>/at,"
            " objects/<id>/events, objects/<id>/zones, zones/<zone>/objects, stats, quarantine)"
        )

    def stats(self) -> Json:
        """Row counts and the store's counters; counts the database cannot give now are ``null``, with why."""
        try:
            counts: dict[str, Any] = self.backend.counts()
        except Exception as exc:  # a database being reopened, or gone: the counters still tell what happens
            counts = {"poses": None, "events": None, "quarantine": None, "counts_error": str(exc)}
        return _encoder.encode({**counts, **self._stats()})

    def objects(self) -> Json:
        rows = self.backend.objects()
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
            payloads = self.backend.trajectory_payloads(object_id, start, end, limit)
            return b"[" + b",".join(payloads) + b"]"
        rows = self.backend.trajectory(object_id, start, end, limit)
        if fmt == "rows":
            fields = ["t", "x", "y", "heading", "seq"]
            return _encoder.encode({**head, "count": len(rows), "fields": fields, "rows": rows})
        if fmt == "columns":
            t, x, y, heading, seq = zip(*rows, strict=True) if rows else ((), (), (), (), ())
            columns = {"t": t, "x": x, "y": y, "heading": heading, "seq": seq}
            return _encoder.encode({**head, "count": len(rows), **columns})
        raise HistoryQueryError(f"parameter format={fmt!r} must be rows, columns or poses")

    def pose_at(self, object_id: str, t: float) -> Json:
        payload = self.backend.pose_at(object_id, t)
        return b'{"t":' + _encoder.encode(t) + b',"pose":' + (payload or b"null") + b"}"

    def events(self, object_id: str, window: TimeRange, kinds: tuple[str, ...], stream: str | None, limit: int) -> Json:
        start, end = window.bounds()
        payloads = self.backend.events(object_id, start, end, kinds=kinds, stream=stream, limit=limit)
        return b"[" + b",".join(payloads) + b"]"

    def _intervals(
        self, window: TimeRange, now: float, *, zone: str | None = None, object_id: str | None = None
    ) -> dict[tuple[str, str], list[tuple[float, float]]]:
        """(object, zone) → the [enter, leave] intervals overlapping the window, clipped to it."""
        start, end = window.bounds()
        until = min(end, now)
        open_since: dict[tuple[str, str], float] = {}
        done: dict[tuple[str, str], list[tuple[float, float]]] = {}

        def close(key: tuple[str, str], t: float) -> None:
            entered = open_since.pop(key)
            lo, hi = max(entered, start), min(t, until)
            if hi >= lo:
                done.setdefault(key, []).append((lo, hi))

        for obj, kind, ref, t in self.backend.interval_events(end, zone=zone, object_id=object_id):
            if kind == "zone-entered" and ref is not None:
                open_since.setdefault((obj, ref), t)
            elif kind == "zone-left" and (obj, ref) in open_since:
                close((obj, ref or ""), t)
            elif kind == "object-lost":
                for key in [key for key in open_since if key[0] == obj]:
                    close(key, t)
        for key in list(open_since):
            close(key, until)
        return done

    def time_in_zones(self, object_id: str, window: TimeRange, now: float) -> Json:
        intervals = self._intervals(window, now, object_id=object_id)
        zones = {
            zone: {"seconds": sum(hi - lo for lo, hi in spans), "intervals": spans}
            for (_, zone), spans in sorted(intervals.items())
        }
        start, end = window.bounds()
        return _encoder.encode(
            {"object": object_id, "from": _json_number(start), "to": _json_number(end), "zones": zones}
        )

    def zone_visitors(self, zone_id: str, window: TimeRange, now: float) -> Json:
        intervals = self._intervals(window, now, zone=zone_id)
        visitors = {
            obj: {"seconds": sum(hi - lo for lo, hi in spans), "intervals": spans}
            for (obj, zone), spans in sorted(intervals.items())
            if zone == zone_id
        }
        start, end = window.bounds()
        head = {"zone": zone_id, "from": _json_number(start), "to": _json_number(end)}
        return _encoder.encode({**head, "objects": visitors})
