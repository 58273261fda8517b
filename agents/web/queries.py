"""The questions the page asks of the room, as Zenoh gets to the context agent and the history store.

Each function is blocking (the web app runs it on a thread of its executor) and sends its gets all at
once before it waits, so asking where 100 objects were costs one round trip, not 100. A question nobody
answers comes back as an :class:`Unanswered` naming the key and what to start.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

import zenoh

TIMEOUT_S = 5.0


class Unanswered(Exception):
    """No agent answered a question, or it answered with an error; the text says which and what to do."""


def get_json(session: zenoh.Session, selector: str, *, timeout: float = TIMEOUT_S) -> Any:
    """The one JSON reply to ``selector``."""
    [value] = get_many(session, [selector], timeout=timeout)
    if isinstance(value, Unanswered):
        raise value
    return value


def get_many(session: zenoh.Session, selectors: Iterable[str], *, timeout: float = TIMEOUT_S) -> list[Any]:
    """The JSON reply to each selector (sent together), or an :class:`Unanswered` in its place."""
    pending = [
        (selector, session.get(selector, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE))
        for selector in selectors
    ]
    answers: list[Any] = []
    for selector, replies in pending:
        answer: Any = None
        for reply in replies:
            if reply.ok is not None:
                answer = json.loads(reply.ok.payload.to_bytes())
                break
            error = reply.err.payload.to_bytes().decode("utf-8", "replace") if reply.err is not None else "?"
            answer = Unanswered(f"{selector}: {_error_text(error)}")
        if answer is None:
            answer = Unanswered(f"no reply to {selector} within {timeout:g} s: {_who(selector)}")
        answers.append(answer)
    return answers


def _error_text(payload: str) -> str:
    try:
        return str(json.loads(payload).get("error", payload))
    except (ValueError, AttributeError):
        return payload


def _who(selector: str) -> str:
    if "/history/" in selector:
        return "is the history store running (`roomsense agent history`, or `roomsense up`)?"
    if "/context/" in selector:
        return "is the context agent running (`roomsense agent context`, or `roomsense up`)?"
    return "is the room running (`roomsense up`)?"


# ---------------------------------------------------------------- the questions


def context_objects(session: zenoh.Session, prefixes: list[str]) -> dict[str, Any]:
    """Every room's ``context/objects``: ``{prefix: [object views] or {"error": text}}``."""
    answers = get_many(session, [f"{prefix}/context/objects" for prefix in prefixes], timeout=2.0)
    return {prefix: _or_error(answer) for prefix, answer in zip(prefixes, answers, strict=True)}


def where_at(session: zenoh.Session, objects: list[tuple[str, str]], t: float) -> dict[str, Any]:
    """Where each ``(prefix, object id)`` was at ``t``: ``{id: {"room", "pose"} or {"error": text}}``."""
    selectors = [f"{prefix}/history/objects/{object_id}/at?t={t!r}" for prefix, object_id in objects]
    answers = get_many(session, selectors)
    return {object_id: _or_error(answer) for (_prefix, object_id), answer in zip(objects, answers, strict=True)}


def trajectory(session: zenoh.Session, prefix: str, object_id: str, start: float, end: float | None) -> Any:
    """The object's poses from ``start`` to ``end`` (None: now), as the history store's rows."""
    bound = "" if end is None else repr(end)
    return get_json(session, f"{prefix}/history/objects/{object_id}/trajectory?_time=[{start!r}..{bound}]")


def trajectories(session: zenoh.Session, objects: list[tuple[str, str]], start: float, end: float) -> dict[str, Any]:
    """:func:`trajectory` of each ``(prefix, object id)``, asked together."""
    selectors = [
        f"{prefix}/history/objects/{object_id}/trajectory?_time=[{start!r}..{end!r}]" for prefix, object_id in objects
    ]
    answers = get_many(session, selectors)
    return {object_id: _or_error(answer) for (_prefix, object_id), answer in zip(objects, answers, strict=True)}


def history_span(session: zenoh.Session, prefixes: list[str]) -> dict[str, Any]:
    """The first and last time any room's history holds: ``{"first", "last", "errors"}``."""
    firsts: list[float] = []
    lasts: list[float] = []
    errors: list[str] = []
    for answer in get_many(session, [f"{prefix}/history/objects" for prefix in prefixes], timeout=3.0):
        if isinstance(answer, Unanswered):
            errors.append(str(answer))
            continue
        for row in answer:
            if row.get("first") is not None:
                firsts.append(float(row["first"]))
            if row.get("last") is not None:
                lasts.append(float(row["last"]))
    return {"first": min(firsts, default=None), "last": max(lasts, default=None), "errors": errors}


def floor_events(session: zenoh.Session, players: list[tuple[str, str]], start: float, end: float) -> list[Any]:
    """Every floor event of each ``(prefix, player)`` from ``start`` to ``end``, in time order."""
    return events(session, players, start, end, "floor")


def events(session: zenoh.Session, subjects: list[tuple[str, str]], start: float, end: float, stream: str) -> list[Any]:
    """The events of ``stream`` (``object``, ``context``, ``floor``) about each ``(prefix, id)`` from ``start`` to
    ``end``, merged in time order (an event about two objects, as proximity is, is stored under its subject)."""
    selectors = [
        f"{prefix}/history/objects/{subject}/events?stream={stream};_time=[{start!r}..{end!r}]"
        for prefix, subject in subjects
    ]
    found: list[Any] = []
    for answer in get_many(session, selectors):
        if not isinstance(answer, Unanswered):
            found.extend(answer)
    found.sort(key=lambda event: (event.get("time", 0.0), event.get("seq", 0)))
    return found


def _or_error(answer: Any) -> Any:
    return {"error": str(answer)} if isinstance(answer, Unanswered) else answer
