"""A KQML performative: a verb followed by ``:keyword value`` pairs.

Keyword and verb lookups ignore case and an optional leading colon, as pykqml's
``KQMLPerformative.get`` does: ``msg.get("reply-with")``, ``msg.get(":REPLY-WITH")``
and ``msg.get("Reply-With")`` find the same value.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

from .errors import MalformedMessage
from .syntax import KString, dumps, encode_line

__all__ = ["Performative"]


def _keyword(name: str) -> str:
    return name if name.startswith(":") else ":" + name


class Performative:
    """One message. ``verb`` keeps the sender's spelling; :attr:`name` is its lower-case form."""

    __slots__ = ("_params", "verb")

    def __init__(self, verb: str, params: Iterable[tuple[str, Any]] = (), /, **keywords: Any) -> None:
        if not isinstance(verb, str) or not verb or verb.startswith(":"):
            raise MalformedMessage(f"a performative needs a verb symbol, got {verb!r}")
        self.verb = verb
        self._params: list[list[Any]] = [[_keyword(k), v] for k, v in params]
        for key, value in keywords.items():
            self.set(key.replace("_", "-"), value)

    @classmethod
    def from_expr(cls, expr: Any) -> Performative:
        """Check that a parsed list is ``(verb :k v ...)`` and wrap it; raises :class:`MalformedMessage`."""
        if type(expr) is not tuple or not expr:
            raise MalformedMessage("a message must be a non-empty list")
        verb = expr[0]
        if type(verb) is not str or not verb or verb.startswith(":"):
            raise MalformedMessage(f"a message must start with a verb symbol, got {dumps(verb)[:60]}")
        if len(expr) % 2 == 0:
            raise MalformedMessage(f"keyword {dumps(expr[-1])[:60]} of {verb} has no value")
        message = cls.__new__(cls)
        message.verb = verb
        params: list[list[Any]] = []
        for i in range(1, len(expr), 2):
            key = expr[i]
            if type(key) is not str or not key.startswith(":") or len(key) < 2:
                raise MalformedMessage(f"element {i} of {verb} should be a :keyword, got {dumps(key)[:60]}")
            params.append([key, expr[i + 1]])
        message._params = params
        return message

    # ------------------------------------------------------------ accessors

    @property
    def name(self) -> str:
        return self.verb.lower()

    def head(self) -> str:
        return self.verb

    def _find(self, keyword: str) -> list[Any] | None:
        wanted = _keyword(keyword).lower()
        for pair in self._params:
            if pair[0].lower() == wanted:
                return pair
        return None

    def get(self, keyword: str, default: Any = None) -> Any:
        pair = self._find(keyword)
        return default if pair is None else pair[1]

    def gets(self, keyword: str) -> str | None:
        """The value as text (a symbol's name, a string's characters, a list's KQML form), or None."""
        value = self.get(keyword)
        if value is None:
            return None
        return str(value) if isinstance(value, str) else dumps(value)

    def set(self, keyword: str, value: Any) -> Performative:
        pair = self._find(keyword)
        if pair is None:
            self._params.append([_keyword(keyword), value])
        else:
            pair[1] = value
        return self

    def sets(self, keyword: str, value: str) -> Performative:
        """Set a keyword to a string literal (pykqml's ``sets``)."""
        return self.set(keyword, KString(value))

    def remove(self, keyword: str) -> None:
        pair = self._find(keyword)
        if pair is not None:
            self._params.remove(pair)

    def __contains__(self, keyword: str) -> bool:
        return self._find(keyword) is not None

    def keywords(self) -> Iterator[tuple[str, Any]]:
        yield from ((key, value) for key, value in self._params)

    def copy(self) -> Performative:
        return Performative(self.verb, [(k, v) for k, v in self._params])

    # ------------------------------------------------------------ forms

    def to_expr(self) -> tuple[Any, ...]:
        items: list[Any] = [self.verb]
        for key, value in self._params:
            items.append(key)
            items.append(value)
        return tuple(items)

    def to_string(self) -> str:
        return dumps(self.to_expr())

    def encode(self) -> bytes:
        """The wire form: one line, newline-terminated."""
        return encode_line(self.to_expr())

    def __str__(self) -> str:
        return self.to_string()

    def __repr__(self) -> str:
        return f"Performative({self.to_string()!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Performative):
            return NotImplemented
        return self.name == other.name and self.to_expr()[1:] == other.to_expr()[1:]

    __hash__ = None  # type: ignore[assignment]
