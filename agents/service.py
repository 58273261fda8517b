"""Plumbing of the room's service agents (context, history): samples on object keys, the queryable, the lifetime."""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Iterable
from typing import Any, ClassVar, Self

import zenoh

from roomsense.protocol import codec
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.keys import Keys

from .context.params import query_params
from .session import reply_error


def decode_from_object(payload: bytes, kind: Any, fmt: codec.Format, object_id: str, noun: str) -> Any:
    """A message published under ``objects/<object_id>/…``; one that names another object is a :class:`DecodeError`."""
    message = codec.decode(payload, kind, fmt)
    if message.object != object_id:
        raise DecodeError(f"{noun} of {message.object!r} published under object {object_id!r}")
    return message


class ServiceAgent(ABC):
    """An agent that serves a queryable on the room's keys and undeclares what it declared on close.

    A query's key below the room prefix is the path handed to :meth:`_reply`; a
    ``query_error`` it raises is answered as an error reply, anything else as an
    internal error (and logged); the query is dropped in every case.
    """

    kind: ClassVar[str]
    """Names the agent in the log."""
    query_error: ClassVar[type[Exception]]
    log: ClassVar[logging.Logger]
    keys: Keys

    @abstractmethod
    def _reply(self, query: zenoh.Query, key: str, path: list[str], params: dict[str, str]) -> None:
        """Answer the query on ``key``."""

    @abstractmethod
    def close(self) -> None: ...

    def _answer(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        try:
            try:
                path = self.keys.relative(key)[1:]
            except KeyExprError as exc:
                raise self.query_error(str(exc)) from None
            self._reply(query, key, path, query_params(query))
        except self.query_error as exc:
            reply_error(query, str(exc))
        except Exception as exc:
            self.log.exception("%s query %s failed", self.kind, query.selector)
            reply_error(query, f"internal error: {exc}")
        finally:
            query.drop()

    def _undeclare(self, entities: Iterable[Any]) -> None:
        """Undeclare each subscriber, queryable, token or publisher; one that fails is logged and skipped."""
        for entity in entities:
            try:
                entity.undeclare()
            except Exception as exc:
                self.log.debug("undeclare: %s", exc)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
