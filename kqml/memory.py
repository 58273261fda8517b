"""An in-memory :class:`~roomsense.kqml.provider.ContextProvider`: a fact store to tell into and ask from.

Useful on its own (a tiny blackboard for KQML agents) and as the reference implementation of
the provider contract. Facts are kept per predicate in insertion order; a *functional*
predicate keeps one fact per key (``functional={"pose": 1}`` makes a new ``(pose stand ...)``
replace the old pose of ``stand``). Thread-safe: tell and untell may come from any thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Collection, Iterable, Mapping
from typing import Any

from .errors import FactRejected, UnknownPredicate
from .provider import Unwatch, WatchCallback

__all__ = ["MemoryProvider"]


def _equal(bound: Any, value: Any) -> bool:
    if type(bound) is tuple and type(value) is tuple:
        return len(bound) == len(value) and all(b is None or _equal(b, v) for b, v in zip(bound, value, strict=True))
    return bound == value


class MemoryProvider:
    """Facts in a dict. ``predicates=None`` serves whatever was told; a collection fixes the served set."""

    def __init__(
        self,
        facts: Iterable[tuple[Any, ...]] = (),
        *,
        predicates: Collection[str] | None = None,
        functional: Mapping[str, int] | None = None,
        read_only: Collection[str] = (),
    ) -> None:
        self._fixed = frozenset(predicates) if predicates is not None else None
        self._functional = dict(functional or {})
        self._read_only = frozenset(read_only)
        self._facts: dict[str, dict[tuple[Any, ...], tuple[Any, ...]]] = {p: {} for p in self._fixed or ()}
        self._lock = threading.Lock()
        self._watchers: list[WatchCallback] = []
        for fact in facts:
            self.assert_fact(fact)

    # ------------------------------------------------------------ synchronous store

    def _check(self, fact: tuple[Any, ...]) -> str:
        if type(fact) is not tuple or not fact or type(fact[0]) is not str:
            raise FactRejected(f"a fact must be a (predicate arg ...) tuple, got {fact!r}")
        predicate = fact[0]
        if self._fixed is not None and predicate not in self._fixed:
            raise UnknownPredicate(predicate, tuple(sorted(self._fixed)))
        try:
            hash(fact)
        except TypeError:
            raise FactRejected(f"fact {fact!r} holds an unhashable value") from None
        return predicate

    def assert_fact(self, fact: tuple[Any, ...]) -> bool:
        """Add a fact now; returns False when it was already there (no change, no notification)."""
        predicate = self._check(fact)
        args = fact[1:]
        with self._lock:
            table = self._facts.setdefault(predicate, {})
            key_len = self._functional.get(predicate)
            key = args[:key_len] if key_len is not None else args
            if table.get(key) == args:
                return False
            table.pop(key, None)
            table[key] = args
        self._notify(frozenset((predicate,)))
        return True

    def retract_fact(self, fact: tuple[Any, ...]) -> bool:
        """Remove a fact now; returns False when it was not there."""
        predicate = self._check(fact)
        args = fact[1:]
        with self._lock:
            table = self._facts.get(predicate, {})
            key_len = self._functional.get(predicate)
            key = args[:key_len] if key_len is not None else args
            if table.get(key) != args:
                return False
            del table[key]
        self._notify(frozenset((predicate,)))
        return True

    def all_facts(self, predicate: str) -> list[tuple[Any, ...]]:
        with self._lock:
            return list(self._facts.get(predicate, {}).values())

    def _notify(self, changed: frozenset[str]) -> None:
        for callback in list(self._watchers):
            callback(changed)

    # ------------------------------------------------------------ ContextProvider

    async def facts(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        with self._lock:
            table = self._facts.get(predicate)
            if table is None:
                raise UnknownPredicate(predicate, tuple(sorted(self._facts)))
            key_len = self._functional.get(predicate)
            if key_len is not None and len(args) >= key_len and all(a is not None for a in args[:key_len]):
                found = table.get(tuple(args[:key_len]))
                candidates: Iterable[tuple[Any, ...]] = () if found is None else (found,)
            else:
                candidates = list(table.values())
        return [
            fact
            for fact in candidates
            if len(fact) == len(args) and all(a is None or _equal(a, v) for a, v in zip(args, fact, strict=True))
        ]

    def predicates(self) -> Collection[str]:
        with self._lock:
            return tuple(self._facts)

    async def tell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        if fact and fact[0] in self._read_only:
            raise FactRejected(f"predicate {fact[0]!r} is read-only here")
        self.assert_fact(fact)

    async def untell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        if fact and fact[0] in self._read_only:
            raise FactRejected(f"predicate {fact[0]!r} is read-only here")
        if not self.retract_fact(fact):
            raise FactRejected(f"no such fact: {fact!r}")

    def watch(self, callback: Callable[[frozenset[str]], None]) -> Unwatch:
        self._watchers.append(callback)

        def unwatch() -> None:
            if callback in self._watchers:
                self._watchers.remove(callback)

        return unwatch
