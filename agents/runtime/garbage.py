"""Counting and logging payloads that cannot be used, without letting them stop an agent.

A flood of bad samples must neither fill the log nor memory: each reason is logged at its
first sample, then at most once every ``log_every_s`` with the count since the last line; the
keys are counted per reason for the ``top`` keys only (the key seen least makes room for a new
one, which starts from the count it replaces: a key that keeps coming rises to the top, one seen
in more than a ``top``-th of a reason's samples is never dropped, and a count is at most what
the key really had plus what it took over).
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

LOG_EVERY_S = 5.0
TOP_KEYS = 16


class GarbageCounter:
    """Counts bad samples per reason and per key, and logs them rate-limited per reason."""

    def __init__(
        self,
        logger: logging.Logger,
        what: str,
        *,
        keep: int = 32,
        top: int = TOP_KEYS,
        log_every_s: float = LOG_EVERY_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._log = logger
        self._what = what
        self._top = top
        self._log_every_s = log_every_s
        self._clock = clock
        self.by_reason: Counter[str] = Counter()
        self.by_key: dict[str, dict[str, int]] = {}
        """Per reason, the counts of its most frequent keys (at most ``top``; see the module's text)."""
        self.recent: deque[tuple[str, str]] = deque(maxlen=keep)
        """The last ``keep`` bad samples' keys and reasons, oldest first."""
        self._logged: dict[str, tuple[float, int]] = {}
        """Per reason: when it was last logged and its count then."""

    @property
    def last(self) -> tuple[str, str] | None:
        """The last bad sample's key and reason."""
        return self.recent[-1] if self.recent else None

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def count(self, key: str, reason: str, detail: str = "") -> None:
        self.by_reason[reason] += 1
        seen = self.by_reason[reason]
        self._count_key(reason, key)
        self.recent.append((key, f"{reason}: {detail}" if detail else reason))
        now = self._clock()
        last = self._logged.get(reason)
        if last is None:
            self._logged[reason] = (now, seen)
            self._log.warning("%s: bad sample #%d on %s (%s) %s", self._what, seen, key, reason, detail)
        elif now - last[0] >= self._log_every_s:
            self._logged[reason] = (now, seen)
            self._log.warning(
                "%s: bad sample #%d on %s (%s) %s [%d more of this reason in %.0f s]",
                self._what,
                seen,
                key,
                reason,
                detail,
                seen - last[1],
                now - last[0],
            )

    def _count_key(self, reason: str, key: str) -> None:
        keys = self.by_key.get(reason)
        if keys is None:
            keys = self.by_key[reason] = {}
        count = keys.get(key)
        if count is not None:
            keys[key] = count + 1
        elif len(keys) < self._top:
            keys[key] = 1
        else:
            least = min(keys, key=keys.__getitem__)
            keys[key] = keys.pop(least) + 1

    def top_keys(self, reason: str) -> list[tuple[str, int]]:
        """The keys counted for ``reason``, most frequent first."""
        return sorted(self.by_key.get(reason, {}).items(), key=lambda pair: (-pair[1], pair[0]))

    def snapshot(self) -> dict[str, dict[str, Any]]:
        """``{reason: {"count": n, "keys": {key: n, …}}}``, the keys most frequent first (what stats show)."""
        return {
            reason: {"count": count, "keys": dict(self.top_keys(reason))}
            for reason, count in sorted(self.by_reason.items())
        }
