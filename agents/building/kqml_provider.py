"""KQML questions about the whole building, answered from the building's state on its own facilitator.

Predicates (lengths cm, angles degrees)::

    (in-room ?obj ?room)              the room each object is in (lost objects are left out)
    (pose ?obj ?x ?y ?heading)        every object's latest pose, whichever room it is in; ?heading nil when unknown
    (lost ?obj)                       objects whose agent's last token went

The building's facilitator takes no tells: poses are told to a room's facilitator, where the object's
reporter is known; a tell here gets an ``error`` saying so.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Collection
from typing import TYPE_CHECKING, Any

from roomsense.kqml.errors import FactRejected, ProviderError, UnknownPredicate
from roomsense.kqml.provider import Unwatch, WatchCallback

if TYPE_CHECKING:
    from .agent import BuildingContextAgent

PREDICATES = ("in-room", "pose", "lost")
ARITY = {"in-room": 2, "pose": 4, "lost": 1}
_AFFECTS = {"room": ("in-room",), "pose": ("pose",), "alive": ("lost", "in-room")}
"""State change names → the predicates whose answers they may change."""


def _matches(fact: tuple[Any, ...], args: tuple[Any, ...]) -> bool:
    return all(bound is None or bound == value for bound, value in zip(args, fact, strict=True))


class BuildingProvider:
    """A :class:`~roomsense.kqml.provider.ContextProvider` on a :class:`BuildingContextAgent`'s state."""

    def __init__(self, agent: BuildingContextAgent, *, coalesce_s: float = 0.02) -> None:
        self.agent = agent
        self.coalesce_s = coalesce_s
        self._callbacks: list[WatchCallback] = []
        self._lock = threading.Lock()
        self._pending: set[str] = set()
        self._timer: threading.Timer | None = None
        self._unwatch_agent: Callable[[], None] | None = None

    def predicates(self) -> Collection[str]:
        return PREDICATES

    async def facts(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        if predicate not in ARITY:
            raise UnknownPredicate(predicate, PREDICATES)
        if len(args) != ARITY[predicate]:
            raise ProviderError(f"({predicate} …) takes {ARITY[predicate]} arguments, got {len(args)}")
        state = self.agent.state
        first = args[0] if isinstance(args[0], str) else None
        with self.agent.lock:
            ids = (
                [first]
                if first is not None and first in state
                else ([] if first is not None else sorted(state.objects))
            )
            objects = [state.objects[o] for o in ids]
            facts: list[tuple[Any, ...]]
            if predicate == "in-room":
                facts = [(o.id, o.room) for o in objects if state.present(o)]
            elif predicate == "pose":
                poses = [(o.id, o.pose) for o in objects if o.pose is not None]
                facts = [(object_id, p.x, p.y, p.heading) for object_id, p in poses]
            else:
                facts = [(o.id,) for o in objects if o.alive is False]
        return [fact for fact in facts if _matches(fact, args)]

    async def tell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        raise FactRejected(self._no_tells())

    async def untell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        raise FactRejected(self._no_tells())

    @staticmethod
    def _no_tells() -> str:
        return (
            "the building's facilitator takes no tells: tell an object's pose to the facilitator of the room"
            " it is in (its [rooms.kqml]), as the object's kqml_reporter"
        )

    # ---------------------------------------------------------------- watching

    def watch(self, callback: WatchCallback) -> Unwatch:
        with self._lock:
            self._callbacks.append(callback)
            if self._unwatch_agent is None:
                self._unwatch_agent = self.agent.watch(self._changed)

        def unwatch() -> None:
            with self._lock:
                if callback in self._callbacks:
                    self._callbacks.remove(callback)

        return unwatch

    def _changed(self, names: frozenset[str]) -> None:
        predicates = {p for name in names for p in _AFFECTS.get(name, ())}
        if not predicates:
            return
        with self._lock:
            self._pending |= predicates
            if self._timer is None:
                self._timer = threading.Timer(self.coalesce_s, self._fire)
                self._timer.daemon = True
                self._timer.start()

    def _fire(self) -> None:
        with self._lock:
            changed, self._pending = frozenset(self._pending), set()
            self._timer = None
            callbacks = list(self._callbacks)
        for callback in callbacks:
            callback(changed)

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            unwatch, self._unwatch_agent = self._unwatch_agent, None
            self._callbacks.clear()
        if unwatch is not None:
            unwatch()
