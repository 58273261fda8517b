"""The content language: predicate patterns with ``?variables``, matched against ground facts.

A pattern is a list whose head is the predicate symbol: ``(pose stand ?x ?y ?heading)``.
A variable is a symbol starting with ``?`` (``?`` alone is an anonymous variable that
matches anything and binds nothing). Facts are ground tuples without the predicate.
"""

from __future__ import annotations

from typing import Any

from .errors import MalformedMessage
from .syntax import dumps

__all__ = ["bind", "is_ground", "is_variable", "match_fact", "split_pattern", "substitute", "variables"]


def is_variable(value: Any) -> bool:
    return type(value) is str and value.startswith("?")


def is_ground(value: Any) -> bool:
    if type(value) is str:
        return not value.startswith("?")
    if type(value) is tuple or type(value) is list:
        return all(is_ground(item) for item in value)
    return True


def variables(value: Any) -> list[str]:
    """Named variables of a pattern, in order of first appearance."""
    found: list[str] = []

    def walk(item: Any) -> None:
        if is_variable(item):
            if item != "?" and item not in found:
                found.append(item)
        elif type(item) is tuple or type(item) is list:
            for child in item:
                walk(child)

    walk(value)
    return found


def split_pattern(pattern: Any) -> tuple[str, tuple[Any, ...]]:
    """``(pred a ?b)`` → ``("pred", ("a", "?b"))``; raises :class:`MalformedMessage` for anything else."""
    if type(pattern) is not tuple or not pattern:
        raise MalformedMessage(f"content must be a (predicate arg ...) list, got {dumps(pattern)[:80]}")
    head = pattern[0]
    if type(head) is not str or not head or head.startswith(("?", ":")):
        raise MalformedMessage(f"content must start with a predicate symbol, got {dumps(head)[:80]}")
    return head, tuple(pattern[1:])


def _unify(pattern: Any, value: Any, bindings: dict[str, Any]) -> bool:
    if type(pattern) is str and pattern.startswith("?"):
        if pattern == "?":
            return True
        bound = bindings.get(pattern, _UNBOUND)
        if bound is _UNBOUND:
            bindings[pattern] = value
            return True
        return bound == value
    if type(pattern) is tuple or type(pattern) is list:
        if type(value) is not tuple and type(value) is not list:
            return False
        if len(pattern) != len(value):
            return False
        return all(_unify(p, v, bindings) for p, v in zip(pattern, value, strict=True))
    return pattern == value


_UNBOUND = object()


def match_fact(args: tuple[Any, ...], fact: tuple[Any, ...], *, trust_ground: bool = False) -> dict[str, Any] | None:
    """Bindings that make ``args`` equal ``fact``, or None.

    With ``trust_ground`` the ground arguments are not compared: the provider already
    applied its own meaning to them (``(near a b 50)`` answers facts *within* 50 cm).
    """
    if len(args) != len(fact):
        return None
    bindings: dict[str, Any] = {}
    for arg, value in zip(args, fact, strict=True):
        if trust_ground and is_ground(arg):
            continue
        if not _unify(arg, value, bindings):
            return None
    return bindings


def substitute(pattern: Any, bindings: dict[str, Any]) -> Any:
    """The pattern with every bound variable replaced by its value."""
    if type(pattern) is str:
        return bindings.get(pattern, pattern) if pattern.startswith("?") else pattern
    if type(pattern) is tuple or type(pattern) is list:
        return tuple(substitute(item, bindings) for item in pattern)
    return pattern


def bind(pattern: tuple[Any, ...], fact: tuple[Any, ...], *, trust_ground: bool = False) -> tuple[Any, ...] | None:
    """The pattern ``(pred args...)`` bound against one fact, or None when they do not match."""
    bindings = match_fact(pattern[1:], fact, trust_ground=trust_ground)
    if bindings is None:
        return None
    return substitute(pattern, bindings)
