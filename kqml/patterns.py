"""TRIPS subscription patterns: ``(tell . *)``, ``(tell &key :content (word . *))``, ``(* &key :sender g)``.

The language is the one TRIPS's Facilitator matches (its manual, "SUBSCRIPTION PATTERNS"):

* ``*`` matches any one element; another atom matches itself (symbols ignore case, strings and
  numbers must be equal);
* a list pattern matches a list of the same length element by element;
* ``. P`` at the end of a list pattern matches the rest of the list, however long, against ``P``
  (``(word . *)``: a list starting with ``word``);
* ``&key`` switches to keyword matching: each following ``:key pattern`` pair needs ``:key`` in the
  list and its value to match ``pattern``; ``:sender g`` also matches a sender in group ``g``;
* a pattern that is an atom other than ``*``, an empty list, or a list not starting with a symbol
  matches nothing (TRIPS's ``MatchNothing``).

:class:`PatternIndex` keeps many subscriptions and finds the ones a message matches by its verb
and the head of its ``:content`` first, so a message is only tested against the patterns that
could match it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from .syntax import KString

__all__ = ["Pattern", "PatternIndex", "compile_pattern", "compile_test", "is_pattern", "match"]

T = TypeVar("T")
InGroup = Callable[[str, str], bool]
Test = Callable[[Any, InGroup], bool]


def _never_in_group(group: str, name: str) -> bool:
    return False


def _symbol(value: Any) -> bool:
    return type(value) is str


def _lower(value: Any) -> Any:
    return value.lower() if type(value) is str else value


def _keyword_value(items: tuple[Any, ...], start: int, keyword: str) -> Any:
    """The value after ``keyword`` (case ignored) among ``items[start:]``, or a miss."""
    for i in range(start, len(items) - 1):
        item = items[i]
        if type(item) is str and item.lower() == keyword:
            return items[i + 1]
    return _MISS


_MISS = object()


def _atom_test(pattern: Any) -> Test:
    if type(pattern) is str:
        wanted = pattern.lower()
        return lambda value, in_group: type(value) is str and value.lower() == wanted
    if isinstance(pattern, KString):
        text = str(pattern)
        return lambda value, in_group: isinstance(value, KString) and str(value) == text
    if isinstance(pattern, int | float) and not isinstance(pattern, bool):
        return lambda value, in_group: (
            isinstance(value, int | float) and not isinstance(value, bool | KString) and value == pattern
        )
    return lambda value, in_group: bool(value == pattern)


def _always(value: Any, in_group: InGroup) -> bool:
    return True


def _never(value: Any, in_group: InGroup) -> bool:
    return False


def compile_test(pattern: Any) -> Test:
    """A function ``(value, in_group) -> bool`` deciding what TRIPS's general matcher decides."""
    if type(pattern) is str and pattern == "*":
        return _always
    if type(pattern) is not tuple:
        return _atom_test(pattern)
    lowered = [p.lower() if type(p) is str else None for p in pattern]
    key_at = lowered.index("&key") if "&key" in lowered else -1
    dot_at = lowered.index(".") if "." in lowered else -1
    if key_at >= 0 and dot_at >= 0:
        return _never
    if key_at < 0 and dot_at < 0:
        size = len(pattern)
        tests = [compile_test(p) for p in pattern]

        def whole(value: Any, in_group: InGroup) -> bool:
            return (
                type(value) is tuple
                and len(value) == size
                and all(test(item, in_group) for test, item in zip(tests, value, strict=True))
            )

        return whole
    if dot_at >= 0:
        if dot_at != len(pattern) - 2:
            return _never
        prefix = [compile_test(p) for p in pattern[:dot_at]]
        rest = compile_test(pattern[-1])

        def dotted(value: Any, in_group: InGroup) -> bool:
            return (
                type(value) is tuple
                and len(value) >= dot_at
                and all(test(item, in_group) for test, item in zip(prefix, value, strict=False))
                and rest(value[dot_at:], in_group)
            )

        return dotted
    if (len(pattern) - key_at - 1) % 2 or any(type(pattern[i]) is not str for i in range(key_at + 1, len(pattern), 2)):
        return _never
    prefix = [compile_test(p) for p in pattern[:key_at]]
    pairs: list[tuple[str, Any, Test | None]] = []
    for i in range(key_at + 1, len(pattern), 2):
        keyword, wanted = pattern[i].lower(), pattern[i + 1]
        if keyword == ":sender":
            if type(wanted) is not str:
                return _never
            pairs.append((keyword, wanted, None))
        else:
            pairs.append((keyword, wanted, compile_test(wanted)))

    def keyed(value: Any, in_group: InGroup) -> bool:
        if type(value) is not tuple or len(value) < key_at:
            return False
        if not all(test(item, in_group) for test, item in zip(prefix, value, strict=False)):
            return False
        for keyword, wanted, test in pairs:
            got = _keyword_value(value, key_at, keyword)
            if got is _MISS:
                return False
            if test is None:
                if type(got) is not str:
                    return False
                if not (wanted == "*" or wanted.lower() == got.lower() or in_group(wanted, got)):
                    return False
            elif not test(got, in_group):
                return False
        return True

    return keyed


def match(pattern: Any, value: Any, in_group: InGroup = _never_in_group) -> bool:
    """Whether ``value`` (a parsed expression) matches ``pattern``, as TRIPS's general matcher decides."""
    return compile_test(pattern)(value, in_group)


@dataclass(frozen=True)
class Pattern:
    """A compiled pattern: the index keys it needs (verb, ``:content`` head, ``:sender``) and its full test."""

    spec: Any
    verb: str | None  # lower case; None: any verb
    content_head: str | None  # lower case; None: any content
    sender: str | None  # lower case: this sender, or a group holding it; None: anyone
    test: Test
    by_index: bool = False  # the index keys decide it alone: (tell . *), (tell &key :content (word . *)) ...

    def matches(self, expr: tuple[Any, ...], in_group: InGroup = _never_in_group) -> bool:
        """Whether the message ``expr`` (``(verb :k v ...)``) matches."""
        return self.test(expr, in_group)


def compile_pattern(spec: Any) -> Pattern:
    """The :class:`Pattern` of a subscription's ``:content``, with the index keys TRIPS's special cases use."""
    if type(spec) is str:
        return Pattern(spec, None, None, None, _always if spec == "*" else _never)
    if type(spec) is not tuple or not spec or not _symbol(spec[0]):
        return Pattern(spec, None, None, None, _never)
    verb = None if spec[0] == "*" else spec[0].lower()
    head = sender = None
    lowered = [_lower(p) for p in spec]
    by_index = len(spec) == 3 and lowered[1:] == [".", "*"]  # (verb . *)
    if "&key" in lowered and "." not in lowered:
        key_at = lowered.index("&key")
        decided = key_at == 1 and (len(spec) - 2) % 2 == 0
        for i in range(key_at + 1, len(spec) - 1, 2):
            value = spec[i + 1]
            if lowered[i] == ":content" and head is None and _head_pattern(value):
                head = value[0].lower()
                decided = decided and len(value) == 3 and _lower(value[1]) == "." and value[2] == "*"
            elif lowered[i] == ":sender" and sender is None and type(value) is str and value != "*":
                sender = value.lower()
            else:
                decided = False
        by_index = decided
    return Pattern(spec, verb, head, sender, compile_test(spec), by_index)


def _head_pattern(value: Any) -> bool:
    return type(value) is tuple and bool(value) and _symbol(value[0]) and value[0] not in ("*", "&key", ".")


def is_pattern(content: Any, ask_verbs: Iterable[str]) -> bool:
    """Whether a ``subscribe``'s content is a TRIPS pattern rather than a KQML ask (``(ask-one :content ...)``)."""
    if type(content) is str:
        return content == "*"
    if type(content) is not tuple or not content or not _symbol(content[0]):
        return False
    lowered = {_lower(p) for p in content if type(p) is str}
    if "&key" in lowered or "." in lowered or "*" in lowered:
        return True
    return content[0].lower() not in set(ask_verbs)


class PatternIndex(Generic[T]):
    """Subscriptions by pattern: ``add(pattern, who)``, ``matching(...)`` → the matching ``who``s.

    Patterns are kept by (verb, ``:content`` head, ``:sender``), each part possibly "any"; a message
    looks up only the few buckets its own verb, head and sender (or the sender's groups) select.
    """

    def __init__(self) -> None:
        self._by_key: dict[tuple[str | None, str | None, str | None], list[tuple[Pattern, T]]] = {}
        self._count = 0
        self._per_who: dict[int, int] = {}

    def __len__(self) -> int:
        return self._count

    def add(self, pattern: Pattern, who: T) -> None:
        self._by_key.setdefault((pattern.verb, pattern.content_head, pattern.sender), []).append((pattern, who))
        self._count += 1
        self._per_who[id(who)] = self._per_who.get(id(who), 0) + 1

    def holds(self, who: T) -> bool:
        """Whether ``who`` has a subscription here."""
        return id(who) in self._per_who

    def remove(self, who: T, spec: Any = None) -> int:
        """Drop ``who``'s subscriptions (only those with this ``spec`` if given); returns how many went."""
        removed = 0
        for key in list(self._by_key):
            kept = [(p, w) for p, w in self._by_key[key] if w is not who or (spec is not None and p.spec != spec)]
            removed += len(self._by_key[key]) - len(kept)
            if kept:
                self._by_key[key] = kept
            else:
                del self._by_key[key]
        self._count -= removed
        left = self._per_who.pop(id(who), 0) - removed
        if left > 0:
            self._per_who[id(who)] = left
        return removed

    def entries(self) -> list[tuple[Pattern, T]]:
        return [entry for bucket in self._by_key.values() for entry in bucket]

    def matching(
        self,
        expr: tuple[Any, ...] | Callable[[], tuple[Any, ...]],
        *,
        verb: str,
        content: Any = None,
        sender: Any = None,
        sender_groups: Callable[[str], Iterable[str]] = lambda name: (),
        in_group: InGroup = _never_in_group,
    ) -> list[T]:
        """The subscribers whose pattern the message ``expr`` matches, each once.

        ``expr`` may be a function giving the message as a list: it is only called when some
        candidate pattern needs more than its index keys to decide.
        """
        by_key = self._by_key
        if not by_key:
            return []
        verbs = (verb.lower(), None)
        head = content[0].lower() if type(content) is tuple and content and type(content[0]) is str else None
        heads = (head, None) if head is not None else (None,)
        senders: list[str | None] = [None]
        if type(sender) is str:
            senders.append(sender.lower())
            senders.extend(sender_groups(sender))
        found: list[T] = []
        seen: set[int] = set()
        for v in verbs:
            for h in heads:
                for s in senders:
                    bucket = by_key.get((v, h, s))
                    if not bucket:
                        continue
                    for pattern, who in bucket:
                        if id(who) in seen:
                            continue
                        if not pattern.by_index:
                            if callable(expr):
                                expr = expr()
                            if not pattern.test(expr, in_group):
                                continue
                        seen.add(id(who))
                        found.append(who)
        return found
