"""A KQML performative: a verb followed by ``:keyword value`` pairs.

Keyword and verb lookups ignore case and an optional leading colon, as pykqml's
``KQMLPerformative.get`` does: ``msg.get("reply-with")``, ``msg.get(":REPLY-WITH")``
and ``msg.get("Reply-With")`` find the same value.

A message read from the wire keeps the bytes it was read from (``from_expr(expr, raw=...)``);
:meth:`Performative.encode` then writes those bytes back unchanged but for the keywords set or
removed since, so a router passes messages on exactly as their senders wrote them.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

from .errors import MalformedMessage
from .syntax import KString, dumps, element_spans, encode_line

__all__ = ["Performative"]


def _keyword(name: str) -> str:
    return name if name.startswith(":") else ":" + name


class Performative:
    """One message. ``verb`` keeps the sender's spelling; :attr:`name` is its lower-case form."""

    __slots__ = ("_dirty", "_params", "_raw", "_raw_verb", "verb")

    def __init__(self, verb: str, params: Iterable[tuple[str, Any]] = (), /, **keywords: Any) -> None:
        if not isinstance(verb, str) or not verb or verb.startswith(":"):
            raise MalformedMessage(f"a performative needs a verb symbol, got {verb!r}")
        self.verb = verb
        self._raw: bytes | None = None
        self._raw_verb = verb
        self._dirty: set[str] = set()
        self._params: list[list[Any]] = [[_keyword(k), v] for k, v in params]
        for key, value in keywords.items():
            self.set(key.replace("_", "-"), value)

    @classmethod
    def from_expr(cls, expr: Any, raw: bytes | None = None) -> Performative:
        """Check that a parsed list is ``(verb :k v ...)`` and wrap it; raises :class:`MalformedMessage`.

        ``raw``, the bytes ``expr`` was parsed from (:meth:`~.syntax.Parser.feed_raw`), is what
        :meth:`encode` writes back as long as the message is not changed.
        """
        if type(expr) is not tuple or not expr:
            raise MalformedMessage("a message must be a non-empty list")
        verb = expr[0]
        if type(verb) is not str or not verb or verb.startswith(":"):
            raise MalformedMessage(f"a message must start with a verb symbol, got {dumps(verb)[:60]}")
        if len(expr) % 2 == 0:
            raise MalformedMessage(f"keyword {dumps(expr[-1])[:60]} of {verb} has no value")
        message = cls.__new__(cls)
        message.verb = verb
        message._raw = raw or None
        message._raw_verb = verb
        message._dirty = set()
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
        if self._raw is not None:
            self._dirty.add(_keyword(keyword).lower())
        return self

    def sets(self, keyword: str, value: str) -> Performative:
        """Set a keyword to a string literal (pykqml's ``sets``)."""
        return self.set(keyword, KString(value))

    def remove(self, keyword: str) -> None:
        pair = self._find(keyword)
        if pair is not None:
            self._params.remove(pair)
            if self._raw is not None:
                self._dirty.add(pair[0].lower())

    def __contains__(self, keyword: str) -> bool:
        return self._find(keyword) is not None

    def keywords(self) -> Iterator[tuple[str, Any]]:
        yield from ((key, value) for key, value in self._params)

    def copy(self) -> Performative:
        twin = Performative(self.verb, [(k, v) for k, v in self._params])
        twin._raw, twin._raw_verb, twin._dirty = self._raw, self._raw_verb, set(self._dirty)
        return twin

    # ------------------------------------------------------------ the sender's bytes

    @property
    def raw(self) -> bytes | None:
        """The bytes this message was read from, or None for a message built here."""
        return self._raw

    def raw_value(self, keyword: str) -> bytes | None:
        """The bytes of one keyword's value as the sender wrote them, while it is unchanged; else None."""
        raw = self._raw
        wanted = _keyword(keyword).lower()
        if raw is None or wanted in self._dirty:
            return None
        spans, _ = element_spans(raw)
        for i in range(1, len(spans) - 1, 2):
            start, end = spans[i]
            if raw[start:end].decode().lower() == wanted:
                value_start, value_end = spans[i + 1]
                return raw[value_start:value_end]
        return None

    def inner(self, keyword: str = "content") -> Performative:
        """The message a keyword's value holds (``forward``, ``broker-one`` ...), keeping its sender's bytes."""
        return Performative.from_expr(self.get(keyword), raw=self.raw_value(keyword))

    def _spliced(self) -> bytes | None:
        """The sender's bytes with the changed keywords rewritten; None when they cannot be used."""
        raw = self._raw
        if raw is None or self.verb != self._raw_verb:
            return None
        if not self._dirty:
            return raw
        spans, close = element_spans(raw)
        first: dict[str, int] = {}
        for i in range(1, len(spans) - 1, 2):
            start, end = spans[i]
            first.setdefault(raw[start:end].decode().lower(), i)
        edits: list[tuple[int, int, bytes]] = []
        appended = [
            f" {key} {dumps(value)}".encode()
            for key, value in self._params
            if key.lower() in self._dirty and key.lower() not in first
        ]
        for keyword in self._dirty:
            pair = self._find(keyword)
            index = first.get(keyword)
            if index is None:
                continue
            if pair is None:
                edits.append((spans[index - 1][1], spans[index + 1][1], b""))
            else:
                start, end = spans[index + 1]
                edits.append((start, end, dumps(pair[1]).encode()))
        edits.sort()
        out: list[bytes] = []
        at = 0
        for start, end, text in edits:
            out.append(raw[at:start])
            out.append(text)
            at = end
        out.append(raw[at:close])
        out.extend(appended)
        out.append(raw[close:])
        return b"".join(out)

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
        """The wire form, newline-terminated: the sender's bytes (changed keywords rewritten), else one line."""
        spliced = self._spliced()
        if spliced is not None:
            return spliced + b"\n"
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
