"""An asyncio KQML client for the facilitator (or any KQML peer that replies with :in-reply-to).

::

    async with KqmlClient("127.0.0.1", 6200, name="lamp") as kqml:
        pose = await kqml.ask_one("(pose stand ?x ?y ?h)")      # ('pose', 'stand', 42.75, 35.6, 90.0) or None
        async with await kqml.subscribe("(in-zone stand ?zone)") as updates:
            async for answer in updates:                          # the answer now, then on every change
                ...

Patterns and facts are tuples or KQML text. ``sorry`` answers become ``None`` / ``False`` / ``[]``;
an ``error`` answer raises :class:`~roomsense.kqml.errors.RemoteError`. Messages that answer
nothing of ours (asks forwarded to us by other agents) arrive on :attr:`KqmlClient.incoming`.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
from collections.abc import AsyncIterator
from typing import Any

from . import auth
from .errors import AuthenticationFailed, KqmlSyntaxError, MalformedMessage, RemoteError, TransportError
from .message import Performative
from .syntax import DEFAULT_MAX_DEPTH, DEFAULT_MAX_MESSAGE_BYTES, KString, Parser, loads

__all__ = ["KqmlClient", "Subscription"]

log = logging.getLogger(__name__)

_CLOSED = object()


def _expr(value: Any) -> Any:
    return loads(value) if isinstance(value, str | bytes) and not isinstance(value, KString) else value


def _comment(message: Performative) -> str:
    return message.gets("comment") or message.gets("content") or message.to_string()


class Subscription:
    """Answers of one ``subscribe``: iterate for the current answer and every change (None = sorry)."""

    def __init__(self, client: KqmlClient, reply_with: str, queue: asyncio.Queue[Any]) -> None:
        self._client = client
        self.reply_with = reply_with
        self._queue = queue
        self._done = False

    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> Any:
        if self._done:
            raise StopAsyncIteration
        message = await self._queue.get()
        if message is _CLOSED:
            self._done = True
            raise StopAsyncIteration
        if message.name == "error":
            raise RemoteError(_comment(message), message)
        if message.name == "sorry":
            return None
        return message.get("content")

    async def next(self, timeout: float | None = None) -> Any:
        async with asyncio.timeout(timeout):
            return await self.__anext__()

    async def cancel(self) -> None:
        """Send ``discard`` for this subscription and stop iterating."""
        if self._done:
            return
        self._done = True
        self._client._waiters.pop(self.reply_with, None)
        if not self._client.closed:
            await self._client.send(Performative("discard", [(":in-reply-to", self.reply_with)]))

    async def __aenter__(self) -> Subscription:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.cancel()


class KqmlClient:
    """One connection to a facilitator; safe to use from many tasks of one event loop."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 6200,
        *,
        name: str | None = None,
        receiver: str | None = "context-manager",
        secret: str | None = None,
        timeout: float = 10.0,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        max_depth: int = DEFAULT_MAX_DEPTH,
    ) -> None:
        self.host = host
        self.port = port
        self.name = name
        self.receiver = receiver
        self.secret = secret
        self.timeout = timeout
        self.incoming: asyncio.Queue[Performative] = asyncio.Queue(maxsize=10000)
        self.incoming_dropped = 0
        self._parser = Parser(max_message_bytes=max_message_bytes, max_depth=max_depth)
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._read_task: asyncio.Task[None] | None = None
        self._waiters: dict[str, asyncio.Queue[Any]] = {}
        self._backlog: list[Performative] = []
        self._ids = itertools.count(1)
        self._closed = False

    # ------------------------------------------------------------ connection

    @property
    def closed(self) -> bool:
        return self._closed

    async def connect(self) -> None:
        try:
            async with asyncio.timeout(self.timeout):
                self._reader, self._writer = await asyncio.open_connection(self.host, self.port)
        except (OSError, TimeoutError) as exc:
            raise TransportError(f"cannot connect to {self.host}:{self.port}: {exc}") from exc
        if self.secret is not None:
            try:
                await self._handshake()
            except BaseException:
                await self.close()
                raise
        self._read_task = asyncio.get_running_loop().create_task(self._read_loop())
        for message in self._backlog:
            self._route(message)
        self._backlog.clear()
        if self.name is not None:
            reply = await self.request(Performative("register", [(":name", self.name)]), receiver=None)
            if reply.name == "error":
                await self.close()
                raise RemoteError(_comment(reply), reply)

    async def _read_one(self) -> Performative:
        assert self._reader is not None
        while not self._backlog:
            data = await self._reader.read(1 << 16)
            if not data:
                raise TransportError("the facilitator closed the connection")
            for item in self._parser.feed(data):
                if not isinstance(item, KqmlSyntaxError):
                    with contextlib.suppress(MalformedMessage):
                        self._backlog.append(Performative.from_expr(item))
        return self._backlog.pop(0)

    async def _handshake(self) -> None:
        assert self.secret is not None
        async with asyncio.timeout(self.timeout):
            challenge = await self._read_one()
            if challenge.name != "challenge":
                raise AuthenticationFailed(f"expected a challenge, got {challenge}")
            await self._write(auth.answer(challenge, self.secret).encode())
            reply = await self._read_one()
        if reply.name != "reply":
            raise AuthenticationFailed(_comment(reply))

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            self._writer.close()
            with contextlib.suppress(Exception):
                await self._writer.wait_closed()
        if self._read_task is not None:
            self._read_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._read_task
        self._fail_waiters()

    async def __aenter__(self) -> KqmlClient:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _fail_waiters(self) -> None:
        for queue in self._waiters.values():
            queue.put_nowait(_CLOSED)
        self._waiters.clear()

    async def _read_loop(self) -> None:
        assert self._reader is not None
        try:
            while True:
                data = await self._reader.read(1 << 16)
                if not data:
                    break
                for item in self._parser.feed(data):
                    if isinstance(item, KqmlSyntaxError):
                        log.warning("unreadable message from %s:%d: %s", self.host, self.port, item)
                        continue
                    try:
                        self._route(Performative.from_expr(item))
                    except MalformedMessage as exc:
                        log.warning("malformed message from %s:%d: %s", self.host, self.port, exc)
        except (ConnectionError, OSError) as exc:
            log.info("connection to %s:%d lost: %s", self.host, self.port, exc)
        finally:
            self._closed = True
            self._fail_waiters()

    def _route(self, message: Performative) -> None:
        in_reply_to = message.get("in-reply-to")
        if in_reply_to is not None:
            queue = self._waiters.get(str(in_reply_to))
            if queue is not None:
                queue.put_nowait(message)
                return
        try:
            self.incoming.put_nowait(message)
        except asyncio.QueueFull:
            self.incoming_dropped += 1
            self.incoming.get_nowait()
            self.incoming.put_nowait(message)

    # ------------------------------------------------------------ sending

    async def _write(self, data: bytes) -> None:
        if self._writer is None or self._closed:
            raise TransportError("not connected")
        try:
            self._writer.write(data)
            await self._writer.drain()
        except (ConnectionError, OSError) as exc:
            raise TransportError(f"send to {self.host}:{self.port} failed: {exc}") from exc

    async def send(self, message: Performative) -> None:
        """Send without waiting for anything (fills in :sender)."""
        if self.name is not None and message.get("sender") is None:
            message.set("sender", self.name)
        await self._write(message.encode())

    def expect(self, reply_with: str) -> asyncio.Queue[Any]:
        """A queue that receives every message answering ``reply_with`` (until :meth:`forget`)."""
        queue: asyncio.Queue[Any] = asyncio.Queue()
        self._waiters[str(reply_with)] = queue
        return queue

    def forget(self, reply_with: str) -> None:
        self._waiters.pop(str(reply_with), None)

    def _prepare(self, message: Performative, receiver: str | None) -> tuple[str, asyncio.Queue[Any]]:
        if receiver is not None and message.get("receiver") is None:
            message.set("receiver", receiver)
        reply_with = f"{self.name or 'client'}-{next(self._ids)}"
        message.set("reply-with", reply_with)
        queue: asyncio.Queue[Any] = asyncio.Queue()
        self._waiters[reply_with] = queue
        return reply_with, queue

    async def request(
        self, message: Performative, *, receiver: str | None = None, timeout: float | None = None
    ) -> Performative:
        """Send with a fresh :reply-with and return the first message that answers it."""
        reply_with, queue = self._prepare(message, receiver)
        try:
            await self.send(message)
            async with asyncio.timeout(self.timeout if timeout is None else timeout):
                reply = await queue.get()
        finally:
            self._waiters.pop(reply_with, None)
        if reply is _CLOSED:
            raise TransportError("connection closed before the answer")
        return reply

    async def replies(
        self, message: Performative, *, receiver: str | None = None, until: frozenset[str] = frozenset({"eos"})
    ) -> AsyncIterator[Performative]:
        """Every answer to ``message`` up to and including one whose verb is in ``until``."""
        reply_with, queue = self._prepare(message, receiver)
        try:
            await self.send(message)
            while True:
                async with asyncio.timeout(self.timeout):
                    reply = await queue.get()
                if reply is _CLOSED:
                    raise TransportError("connection closed before the last answer")
                yield reply
                if reply.name in until or reply.name in ("error", "sorry"):
                    return
        finally:
            self._waiters.pop(reply_with, None)

    # ------------------------------------------------------------ the bridge's verbs

    async def _ask(self, verb: str, pattern: Any, receiver: str | None, **extra: Any) -> Any:
        message = Performative(verb, [(":content", _expr(pattern))])
        for key, value in extra.items():
            if value is not None:
                message.set(key, _expr(value))
        reply = await self.request(message, receiver=receiver or self.receiver)
        if reply.name == "error":
            raise RemoteError(_comment(reply), reply)
        if reply.name == "sorry":
            return None
        return reply.get("content")

    async def ask_one(self, pattern: Any, *, receiver: str | None = None) -> Any:
        """The pattern with its variables bound, or None."""
        return await self._ask("ask-one", pattern, receiver)

    async def ask_all(self, pattern: Any, *, aspect: Any = None, receiver: str | None = None) -> list[Any]:
        answer = await self._ask("ask-all", pattern, receiver, aspect=aspect)
        return [] if answer is None else list(answer)

    async def ask_if(self, pattern: Any, *, receiver: str | None = None) -> bool:
        answer = await self._ask("ask-if", pattern, receiver)
        return answer is not None and answer != "false"

    async def stream_all(self, pattern: Any, *, receiver: str | None = None) -> AsyncIterator[Any]:
        message = Performative("stream-all", [(":content", _expr(pattern))])
        async for reply in self.replies(message, receiver=receiver or self.receiver):
            if reply.name == "error":
                raise RemoteError(_comment(reply), reply)
            if reply.name == "tell":
                yield reply.get("content")

    async def subscribe(self, pattern: Any, *, ask: str = "ask-one", receiver: str | None = None) -> Subscription:
        """Subscribe to an ask; iterate the result for the immediate answer and every change."""
        inner = Performative(ask, [(":content", _expr(pattern))])
        message = Performative("subscribe", [(":content", inner.to_expr())])
        reply_with, queue = self._prepare(message, receiver or self.receiver)
        try:
            await self.send(message)
        except BaseException:
            self._waiters.pop(reply_with, None)
            raise
        return Subscription(self, reply_with, queue)

    async def _assert(self, verb: str, fact: Any, receiver: str | None) -> None:
        reply = await self.request(Performative(verb, [(":content", _expr(fact))]), receiver=receiver or self.receiver)
        if reply.name == "error":
            raise RemoteError(_comment(reply), reply)

    async def tell(self, fact: Any, *, receiver: str | None = None) -> None:
        await self._assert("tell", fact, receiver)

    async def untell(self, fact: Any, *, receiver: str | None = None) -> None:
        await self._assert("untell", fact, receiver)

    async def reply_to(self, request: Performative, verb: str, content: Any = None) -> None:
        """Answer a message from :attr:`incoming` (sets :receiver and :in-reply-to)."""
        reply = Performative(verb)
        if request.get("sender") is not None:
            reply.set("receiver", request.get("sender"))
        if request.get("reply-with") is not None:
            reply.set("in-reply-to", request.get("reply-with"))
        if content is not None:
            reply.set("content", _expr(content))
        await self.send(reply)
