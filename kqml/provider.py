"""The interface the KQML bridge answers from: a :class:`ContextProvider`.

The bridge turns every content pattern into one :meth:`ContextProvider.facts` call and
binds the pattern's variables from the facts it gets back. Predicates the smart room serves
(all lengths in cm, angles in degrees, times in Unix seconds)::

    (pose ?obj ?x ?y ?heading)        current pose; ?heading is nil when unknown
    (in-zone ?obj ?zone)              the object is inside the zone
    (near ?a ?b ?cm)                  ?a and ?b are ?cm apart; a *number* bound in the third place
                                      asks for pairs within that many cm (the answer keeps the number)
    (facing ?obj ?target)             ?obj's heading points at ?target
    (on-tile ?player ?tile)           a floor tile is stepped on by a player
    (location ?terminal ?x ?y)        a terminal's location estimate
    (trajectory ?obj t1 t2 ?points)   history: ?points is a list of (time x y heading) between t1 and t2
    (where-at ?obj t ?x ?y)           history: where ?obj was at time t

Contract of :meth:`facts`: ``args`` has one entry per argument of the pattern; ``None`` stands for
an argument that is (or contains) a variable, anything else is a bound value the provider must
apply with its own meaning (equality for most, "within" for ``near``'s distance, a time range for
``trajectory``). It returns full fact tuples *without* the predicate, each as long as ``args``;
the bridge binds variables positionally and checks repeated variables, it does not re-check the
bound arguments. Values are symbols (``str``), numbers, :class:`~roomsense.kqml.syntax.KString`,
``None`` (written ``nil``) or tuples of these.

:meth:`watch` callbacks may be called from any thread (a Zenoh callback, a timer); the bridge
hops onto its own event loop before doing anything, so a callback returns at once.

A provider that needs to know *who* tells (a room that takes poses only from a named reporter)
also implements :class:`TellerAware`: the bridge then calls ``tell_by`` / ``untell_by`` with a
:class:`Teller` instead of ``tell`` / ``untell``.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from .errors import FactRejected, ProviderError, UnknownPredicate

__all__ = [
    "ContextProvider",
    "FactRejected",
    "ProviderError",
    "Teller",
    "TellerAware",
    "UnknownPredicate",
    "Unwatch",
    "WatchCallback",
]

WatchCallback = Callable[[frozenset[str]], None]
Unwatch = Callable[[], None]


@runtime_checkable
class ContextProvider(Protocol):
    """What the KQML bridge needs from the room's context (or from any fact source)."""

    async def facts(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        """Facts of ``predicate`` matching the bound ``args``; raises :class:`UnknownPredicate`."""
        ...

    def predicates(self) -> Collection[str]:
        """The predicates this provider answers (the bridge advertises them to the facilitator)."""
        ...

    async def tell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        """Assert ``fact`` (predicate first); raise :class:`ProviderError` to make the bridge answer ``error``."""
        ...

    async def untell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        """Retract ``fact`` (predicate first); raise :class:`ProviderError` to refuse."""
        ...

    def watch(self, callback: WatchCallback) -> Unwatch:
        """Call ``callback(changed_predicates)`` after every change; returns a function that stops it."""
        ...


def _never() -> bool:
    return False


@dataclass(frozen=True)
class Teller:
    """Who sent a tell, as the facilitator knows it.

    ``name`` is the message's ``:sender`` (the facilitator only lets a connection use a name it
    registered, else it writes the connection's own name); ``registered`` says the connection
    registered that name itself; ``holds()`` is true while the connection is open and still
    registered under it (it may be called from any thread).
    """

    name: str
    registered: bool = False
    holds: Callable[[], bool] = _never


@runtime_checkable
class TellerAware(Protocol):
    """A provider told who tells: the bridge calls these instead of ``tell`` and ``untell``."""

    async def tell_by(self, fact: tuple[Any, ...], *, teller: Teller) -> None: ...

    async def untell_by(self, fact: tuple[Any, ...], *, teller: Teller) -> None: ...
