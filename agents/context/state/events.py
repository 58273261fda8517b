"""Numbering of the derived context events, and the names of the predicates they changed."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

Clock = Callable[[], tuple[float, str]]
"""Gives ``(unix seconds, hlc string)`` for the next derived event."""


def wall_clock() -> tuple[float, str]:
    return time.time(), ""


class EventSource:
    """Makes the derived events, numbered by one counter that starts at ``seq_base``.

    Every part of the state makes its events here, so the numbers follow the order the events
    are made in, whichever rule made them. :attr:`changed` collects the names of the predicates
    changed since its owner last cleared it.
    """

    __slots__ = ("_clock", "changed", "seq")

    def __init__(self, clock: Clock = wall_clock, seq_base: int = 0) -> None:
        self._clock = clock
        self.seq = seq_base
        """The number of the last event made."""
        self.changed: set[str] = set()

    def make(self, cls: type, **fields: Any) -> Any:
        self.seq += 1
        now, hlc = self._clock()
        return cls(seq=self.seq, time=now, hlc=hlc, **fields)
