"""Counting and logging payloads that cannot be used, without letting them stop an agent."""

from __future__ import annotations

import logging
from collections import Counter, deque


class GarbageCounter:
    """Counts bad samples per reason and logs them with their key (the first of each reason, then every 1000th)."""

    def __init__(self, logger: logging.Logger, what: str, *, keep: int = 32) -> None:
        self._log = logger
        self._what = what
        self.by_reason: Counter[str] = Counter()
        self.recent: deque[tuple[str, str]] = deque(maxlen=keep)
        """The last ``keep`` bad samples' keys and reasons, oldest first."""

    @property
    def last(self) -> tuple[str, str] | None:
        """The last bad sample's key and reason."""
        return self.recent[-1] if self.recent else None

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def count(self, key: str, reason: str, detail: str = "") -> None:
        self.by_reason[reason] += 1
        self.recent.append((key, f"{reason}: {detail}" if detail else reason))
        seen = self.by_reason[reason]
        if seen == 1 or seen % 1000 == 0:
            self._log.warning("%s: bad sample #%d on %s (%s) %s", self._what, seen, key, reason, detail)
