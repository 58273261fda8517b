"""Exceptions raised by :mod:`roomsense.kqml`.

Everything derives from :class:`KqmlError`, so a caller can catch the whole package's
failures in one clause and still tell syntax, message, provider and transport errors apart.
"""

from __future__ import annotations


class KqmlError(Exception):
    """Base class of every error raised by roomsense.kqml."""


class KqmlSyntaxError(KqmlError, ValueError):
    """The byte stream is not valid KQML; ``offset`` is the stream offset where the problem was found."""

    def __init__(self, reason: str, *, offset: int = -1, excerpt: str = "") -> None:
        self.reason = reason
        self.offset = offset
        self.excerpt = excerpt
        where = f" at byte {offset}" if offset >= 0 else ""
        near = f" near {excerpt!r}" if excerpt else ""
        super().__init__(f"{reason}{where}{near}")


class MessageTooLarge(KqmlSyntaxError):
    """A message grew past the parser's size limit; the parser skips the rest of it."""


class NestingTooDeep(KqmlSyntaxError):
    """A message nests lists deeper than the parser's depth limit; the parser skips the rest of it."""


class LimitError(KqmlError, ValueError):
    """A parser limit (message size, nesting depth) is out of range."""


class SerializeError(KqmlError, ValueError):
    """A Python value has no KQML form (a NaN, an unsupported type, an unencodable string)."""


class MalformedMessage(KqmlError, ValueError):
    """A well-formed expression is not a valid performative (no verb, a keyword without value, a bad content)."""


class ProviderError(KqmlError):
    """A context provider refused a request; the bridge answers the requester with an ``error``."""


class UnknownPredicate(ProviderError, LookupError):
    """The provider does not serve this predicate."""

    def __init__(self, predicate: str, served: tuple[str, ...] = ()) -> None:
        self.predicate = predicate
        self.served = served
        listing = f"; served: {', '.join(served)}" if served else ""
        super().__init__(f"unknown predicate {predicate!r}{listing}")


class FactRejected(ProviderError, ValueError):
    """A told or untold fact is not acceptable to the provider (wrong arity, wrong types, read-only predicate)."""


class TransportError(KqmlError, ConnectionError):
    """A connection to a KQML peer failed or was closed."""


class AuthenticationFailed(TransportError):
    """The facilitator refused the shared-secret handshake."""


class RemoteError(KqmlError):
    """The peer answered a request with ``error``; ``comment`` is its reason."""

    def __init__(self, comment: str, message: object = None) -> None:
        self.comment = comment
        self.message = message
        super().__init__(comment)
