"""An asyncio KQML client for the facilitator (or any KQML peer that replies with :in-reply-to).

::

    async with KqmlClient("127.0.0.1", 6200, name="lamp") as kqml:
        pose = await kqml.ask_one("(pose stand ?x ?y ?h)")      # ('pose', 'stand', 42.75, 35.6, 90.0) or None
        async with await kqml.subscribe("(in-zone stand ?zone)") as updates:
            async for answer in updates:                          # the answer now, then on every change
                ...

Over TLS with per-agent credentials: ``KqmlClient(host, port, name="app.operator", user="app.operator",
secret=<its password>, ssl=ssl.create_default_context(cafile="ca.pem"))``.

Patterns and facts are tuples or KQML text. ``sorry`` answers become ``None`` / ``False`` / ``[]``;
an ``error`` answer raises :class:`~roomsense.kqml.errors.RemoteError`. Messages that answer
nothing of ours (asks forwarded to us by other agents) arrive on :attr:`KqmlClient.incoming`.

With ``reconnect=True`` a lost connection (the facilitator restarted, the network failed) is
opened again with backoff (0.05 s doubling to 0.5 s), the name registered again and every live
subscription sent again, so its updates go on; this is said through ``on_status``. A request
whose answer was on its way when the connection was lost fails with
:class:`~roomsense.kqml.errors.TransportError`; sends wait up to ``timeout`` for the connection to
be back. When it is not back within ``reconnect_timeout`` seconds, the client gives up: its
subscriptions and requests raise :class:`~roomsense.kqml.errors.TransportError`. Without
``reconnect``, they raise it as soon as the connection is lost.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import ssl as _ssl
from collections.abc import AsyncIterator, Callable
from typing import Any

from . import auth
from .errors import AuthenticationFailed, KqmlError, KqmlSyntaxError, MalformedMessage, RemoteError, TransportError
from .message import Performative
from .syntax import DEFAULT_MAX_DEPTH, DEFAULT_MAX_MESSAGE_BYTES, KString, Parser, loads

__all__ = ["KqmlClient", "Subscription"]

log = logging.getLogger(__name__)

RECONNECT_MIN_S = 0.05
RECONNECT_MAX_S = 0.5
"""Backoff between reconnection attempts: the facilitator is found within half a second of being back."""


class _Ended:
    """Put on a waiter's queue when its connection ends: ``reason`` None when the client was closed."""

    def __init__(self, reason: str | None) -> None:
        self.reason = reason


_CLOSED = _Ended(None)


def _expr(value: Any) -> Any:
    return loads(value) if isinstance(value, str | bytes) and not isinstance(value, KString) else value


def _comment(message: Performative) -> str:
    return message.gets("comment") or message.gets("content") or message.to_string()


class Subscription:
    """Answers of one ``subscribe``: iterate for the current answer and every change (None = sorry).

    Iteration ends when the subscription is cancelled or the client closed; it raises
    :class:`~roomsense.kqml.errors.TransportError` when the connection is lost for good.
    """

    def __init__(self, client: KqmlClient, reply_with: str, queue: asyncio.Queue[Any]) -> None:
        self._client = client
        self.reply_with = reply_with
        self._queue = queue
        self._done = False

    def __aiter__(self) -> Subscription:
        return self

    async def message(self, timeout: float | None = None) -> Performative | None:
        """The next message answering the subscription as it came (``tell``, ``sorry``, ``error``); None at its end."""
        if self._done:
            return None
        async with asyncio.timeout(timeout):
            message = await self._queue.get()
        if isinstance(message, _Ended):
            self._end()
            if message.reason is not None:
                raise TransportError(message.reason)
            return None
        if message.name == "error":  # the subscription was refused: nothing more comes, nothing to send again
            self._end()
        return message

    def _end(self) -> None:
        self._done = True
        self._client._waiters.pop(self.reply_with, None)
        self._client._standing.pop(self.reply_with, None)

    async def __anext__(self) -> Any:
        message = await self.message()
        if message is None:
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
        self._end()
        if self._client.connected:
            with contextlib.suppress(TransportError):
                await self._client.send(Performative("discard", [(":in-reply-to", self.reply_with)]))

    async def __aenter__(self) -> Subscription:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.cancel()


def _log_status(text: str) -> None:
    log.warning("%s", text)


class KqmlClient:
    """One connection to a facilitator; safe to use from many tasks of one event loop.

    ``secret`` answers the facilitator's challenge: the room's shared secret, or with ``user`` that
    agent's own password (per-agent credentials). ``ssl`` (a client :class:`ssl.SSLContext`) speaks
    TLS, checking the facilitator's certificate for ``server_hostname`` (default: ``host``).

    ``reconnect``: open the connection again when it is lost and resubscribe (see the module's
    docstring), for up to ``reconnect_timeout`` seconds; ``on_status`` hears about losses,
    reconnections and giving up, one line each (default: the log, as warnings).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 6200,
        *,
        name: str | None = None,
        receiver: str | None = "context-manager",
        secret: str | None = None,
        user: str | None = None,
        ssl: _ssl.SSLContext | None = None,
        server_hostname: str | None = None,
        timeout: float = 10.0,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        max_depth: int = DEFAULT_MAX_DEPTH,
        reconnect: bool = False,
        reconnect_timeout: float = 60.0,
        on_status: Callable[[str], None] = _log_status,
    ) -> None:
        self.host = host
        self.port = port
        self.name = name
        self.receiver = receiver
        self.secret = secret
        self.user = user
        self.ssl = ssl
        self.server_hostname = server_hostname
        self.timeout = timeout
        self.reconnect = reconnect
        self.reconnect_timeout = reconnect_timeout
        self.on_status = on_status
        self.reconnects = 0
        """How many times the connection was opened again."""
        self.incoming: asyncio.Queue[Performative] = asyncio.Queue(maxsize=10000)
        self.incoming_dropped = 0
        self._max_message_bytes = max_message_bytes
        self._max_depth = max_depth
        self._parser = self._new_parser()
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._read_task: asyncio.Task[None] | None = None
        self._waiters: dict[str, asyncio.Queue[Any]] = {}
        self._standing: dict[str, Performative] = {}
        self._backlog: list[Performative] = []
        self._ids = itertools.count(1)
        self._connected = asyncio.Event()
        self._closed = False
        self._closing = False

    # ------------------------------------------------------------ connection

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def closed(self) -> bool:
        """Closed by :meth:`close`, or lost for good."""
        return self._closed

    @property
    def connected(self) -> bool:
        """Connected now (False while it reconnects)."""
        return self._connected.is_set() and not self._closed

    def _new_parser(self) -> Parser:
        return Parser(max_message_bytes=self._max_message_bytes, max_depth=self._max_depth)

    async def connect(self) -> None:
        """Open the connection (authenticate, register); a failure here is never retried."""
        await self._establish(self.timeout)
        self._connected.set()
        self._read_task = asyncio.get_running_loop().create_task(self._run())

    async def _establish(self, timeout: float) -> None:
        """Open a connection, answer the challenge and register; what else came meanwhile waits in the backlog."""
        self._parser = self._new_parser()
        self._backlog = []
        try:
            async with asyncio.timeout(timeout):
                self._reader, self._writer = await asyncio.open_connection(
                    self.host,
                    self.port,
                    ssl=self.ssl,
                    server_hostname=(self.server_hostname or self.host) if self.ssl is not None else None,
                )
        except (OSError, TimeoutError) as exc:
            raise TransportError(f"cannot connect to {self.address}: {exc or type(exc).__name__}") from exc
        try:
            if self.secret is not None:
                await self._handshake()
            if self.name is not None:
                await self._register(timeout)
        except TimeoutError:
            self._drop_connection()
            tls = "TLS" if self.ssl is not None else "plain TCP"
            raise TransportError(
                f"the facilitator at {self.address} did not answer within {timeout:g} s over {tls} "
                "(a TLS facilitator needs this client's ssl context; a plain one none)"
            ) from None
        except BaseException:
            self._drop_connection()
            raise

    def _drop_connection(self) -> None:
        writer, self._writer, self._reader = self._writer, None, None
        if writer is not None:
            writer.close()

    async def _read_more(self) -> None:
        assert self._reader is not None
        data = await self._reader.read(1 << 16)
        if not data:
            raise TransportError(f"the facilitator at {self.address} closed the connection")
        for item in self._parser.feed(data):
            if not isinstance(item, KqmlSyntaxError):
                with contextlib.suppress(MalformedMessage):
                    self._backlog.append(Performative.from_expr(item))

    async def _read_one(self) -> Performative:
        while not self._backlog:
            await self._read_more()
        return self._backlog.pop(0)

    async def _handshake(self) -> None:
        assert self.secret is not None
        async with asyncio.timeout(self.timeout):
            challenge = await self._read_one()
            if challenge.name != "challenge":
                raise AuthenticationFailed(f"expected a challenge, got {challenge}")
            await self._write_now(auth.answer(challenge, self.secret, user=self.user).encode())
            reply = await self._read_one()
        if reply.name != "reply":
            raise AuthenticationFailed(_comment(reply))

    async def _register(self, timeout: float) -> None:
        assert self.name is not None
        reply_with = f"{self.name}-{next(self._ids)}"
        message = Performative("register", [(":name", self.name), (":reply-with", reply_with), (":sender", self.name)])
        await self._write_now(message.encode())
        async with asyncio.timeout(timeout):
            seen = 0
            while True:
                while seen < len(self._backlog):
                    reply = self._backlog[seen]
                    if reply.name == "challenge":  # the facilitator wants credentials this client was not given
                        raise AuthenticationFailed(
                            f"the facilitator at {self.address} asks for credentials: give this client its "
                            "secret (and, for per-agent credentials, its user)"
                        )
                    if str(reply.get("in-reply-to")) == reply_with:
                        del self._backlog[seen]
                        if reply.name == "error":
                            raise RemoteError(_comment(reply), reply)
                        return
                    seen += 1
                await self._read_more()

    async def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        self._closed = True
        writer = self._writer
        self._drop_connection()
        if writer is not None:
            with contextlib.suppress(Exception):
                await writer.wait_closed()
        if self._read_task is not None:
            self._read_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._read_task
        self._end_waiters(_CLOSED, standing=True)
        self._connected.set()  # senders waiting for a reconnection learn that it is closed

    async def __aenter__(self) -> KqmlClient:
        try:
            await self.connect()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _end_waiters(self, ended: _Ended, *, standing: bool) -> None:
        """Tell waiting requests (and, with ``standing``, subscriptions too) that their connection ended."""
        for reply_with in list(self._waiters):
            if standing or reply_with not in self._standing:
                self._waiters.pop(reply_with).put_nowait(ended)

    async def _run(self) -> None:
        """Read and route until the connection ends; then reconnect (or give up) and read on."""
        while True:
            reason = await self._read_connection()
            if self._closing:
                return
            self._connected.clear()
            self._drop_connection()
            lost = f"connection to the facilitator at {self.address} lost ({reason})"
            self._end_waiters(_Ended(f"{lost} before the answer"), standing=False)
            if not self.reconnect:
                self._give_up(lost)
                return
            self.on_status(f"{lost}; reconnecting for up to {self.reconnect_timeout:g} s")
            failure = await self._reconnect()
            if failure is not None:
                self._give_up(f"{lost} and not back within {self.reconnect_timeout:g} s: {failure}")
                return

    async def _read_connection(self) -> str:
        """Route what the connection brings until it ends; returns why it ended."""
        try:
            while True:
                for message in self._backlog:
                    self._route(message)
                self._backlog.clear()
                if self._reader is None:
                    return "closed"
                await self._read_more()
        except TransportError as exc:
            return str(exc).removeprefix(f"the facilitator at {self.address} ")
        except (ConnectionError, OSError) as exc:
            return str(exc) or type(exc).__name__

    async def _reconnect(self) -> str | None:
        """Open the connection again with backoff and resubscribe; None when done, else the last failure."""
        loop = asyncio.get_running_loop()
        started = loop.time()
        delay = RECONNECT_MIN_S
        while True:
            await asyncio.sleep(delay)
            if self._closing:
                return "the client was closed"
            left = self.reconnect_timeout - (loop.time() - started)
            try:
                if left <= 0:
                    raise TransportError("no time left")
                await self._establish(min(self.timeout, left))
                await self._resubscribe()
            except (KqmlError, OSError) as exc:
                self._drop_connection()
                if loop.time() - started + delay >= self.reconnect_timeout:
                    return str(exc)
                delay = min(delay * 2, RECONNECT_MAX_S)
                continue
            self.reconnects += 1
            self._connected.set()
            count = len(self._standing)
            self.on_status(
                f"reconnected to the facilitator at {self.address} after {loop.time() - started:.1f} s;"
                f" resubscribed {count} subscription{'' if count == 1 else 's'}"
            )
            return None

    async def _resubscribe(self) -> None:
        """Send every standing message again, also those made while this ran; nothing awaits after the last."""
        sent: set[str] = set()
        while pending := [(key, message) for key, message in self._standing.items() if key not in sent]:
            for key, message in pending:
                await self._write_now(message.encode())
                sent.add(key)

    def _give_up(self, reason: str) -> None:
        self._closed = True
        if self.reconnect or self._standing:
            self.on_status(reason)
        self._end_waiters(_Ended(reason), standing=True)
        self._connected.set()  # senders waiting for a reconnection learn that it is over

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

    async def _write_now(self, data: bytes) -> None:
        writer = self._writer
        if writer is None:
            raise TransportError(f"not connected to {self.address}")
        try:
            writer.write(data)
            await writer.drain()
        except (ConnectionError, OSError) as exc:
            raise TransportError(f"send to {self.address} failed: {exc}") from exc

    async def _write(self, data: bytes) -> None:
        if not self._connected.is_set() and not self._closed and self.reconnect:
            try:
                async with asyncio.timeout(self.timeout):
                    await self._connected.wait()
            except TimeoutError:
                raise TransportError(
                    f"not connected to {self.address}: still reconnecting after {self.timeout:g} s"
                ) from None
        if self._closed or not self._connected.is_set():
            raise TransportError(f"not connected to {self.address}")
        await self._write_now(data)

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
        if isinstance(reply, _Ended):
            raise TransportError(reply.reason or "the client was closed before the answer")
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
                if isinstance(reply, _Ended):
                    raise TransportError(reply.reason or "the client was closed before the last answer")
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
        if message.get("receiver") is None and (receiver or self.receiver) is not None:
            message.set("receiver", receiver or self.receiver)
        return await self.standing(message)

    async def standing(self, message: Performative) -> Subscription:
        """Send a message whose answers keep coming (a ``subscribe`` as it is) and follow its answers.

        Its ``:reply-with`` is kept (one is made up when it has none); with ``reconnect`` the
        message is sent again after every reconnection, so its answers go on.
        """
        if self.name is not None and message.get("sender") is None:
            message.set("sender", self.name)
        if message.get("reply-with") is None:
            message.set("reply-with", f"{self.name or 'client'}-{next(self._ids)}")
        reply_with = str(message.get("reply-with"))
        queue: asyncio.Queue[Any] = asyncio.Queue()
        self._waiters[reply_with] = queue
        if self._closed:
            self._waiters.pop(reply_with, None)
            raise TransportError(f"not connected to {self.address}")
        self._standing[reply_with] = message
        try:
            if self.connected:
                await self._write_now(message.encode())
            elif not self.reconnect:
                raise TransportError(f"not connected to {self.address}")
        except TransportError:
            if not self.reconnect:
                self._waiters.pop(reply_with, None)
                self._standing.pop(reply_with, None)
                raise
            # The connection is being lost: the reconnection sends the message again.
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
