"""Callbacks told which predicates changed, called outside the state's lock."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

Watcher = Callable[[frozenset[str]], None]
Unwatch = Callable[[], None]

log = logging.getLogger(__name__)


class Watchers:
    """A set of :data:`Watcher` callbacks; one that raises is logged and the others still run."""

    def __init__(self) -> None:
        self._callbacks: list[Watcher] = []
        self._lock = threading.Lock()

    def add(self, callback: Watcher) -> Unwatch:
        """Call ``callback(changed predicates)`` on every :meth:`notify`; returns the function that stops it."""
        with self._lock:
            self._callbacks.append(callback)

        def unwatch() -> None:
            with self._lock:
                if callback in self._callbacks:
                    self._callbacks.remove(callback)

        return unwatch

    def notify(self, changed: frozenset[str]) -> None:
        with self._lock:
            callbacks = list(self._callbacks)
        for callback in callbacks:
            try:
                callback(changed)
            except Exception:
                log.exception("a watcher failed")
