"""HLC stamps of derived events: taken when an event is made, and put with the event.

A context agent numbers and stamps its events as it derives them (so their ``seq``, ``time`` and ``hlc``
agree), then puts them after its lock is released. :class:`EventStamps` keeps each stamp until its event
is put with that same timestamp, so a subscriber's sample timestamp is the event's ``hlc``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from .session import put_message

KEEP = 10_000
"""Stamps kept for events not put (yet); beyond this the oldest are forgotten and a fresh one is taken."""


class EventStamps:
    """The stamps of one agent's derived events, on the session ``session()`` gives (looked up when needed)."""

    def __init__(self, session: Callable[[], zenoh.Session]) -> None:
        self._session = session
        self._kept: dict[str, zenoh.Timestamp] = {}

    def clock(self) -> tuple[float, str]:
        """A fresh stamp as ``(unix seconds, hlc string)``, kept for the event it stamps."""
        timestamp = self._session().new_timestamp()
        hlc = str(timestamp)
        self._kept[hlc] = timestamp
        return timestamp.get_time_as_ntp64().as_secs_f64(), hlc

    def put(self, publisher: zenoh.Publisher, events: Iterable[Any]) -> int:
        """Put every event with the timestamp it was stamped with (a fresh one if it was not); returns how many."""
        kept, session = self._kept, self._session()
        count = 0
        for event in events:
            put_message(publisher, "", event, timestamp=kept.pop(event.hlc, None) or session.new_timestamp())
            count += 1
        if len(kept) > KEEP:
            kept.clear()
        return count

    def clear(self) -> None:
        """Forget the stamps kept (a rebuild's events are not published)."""
        self._kept.clear()
