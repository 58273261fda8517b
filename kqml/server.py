"""The KQML TCP server: many connections, a facilitator for routing and a bridge for context.

Transport only moves bytes: each connection feeds its bytes to its own incremental
:class:`~roomsense.kqml.syntax.Parser` and writes whole serialized messages. Safety rules:

* what the server says itself is serialized by this package; a message it passes on between agents
  is the sender's own bytes as the parser accepted them (well-formed by construction), only the
  envelope keywords the facilitator sets rewritten, so routing is verbatim;
* a connection's unsent output is bounded (``send_buffer_limit`` bytes): a subscriber that does
  not read is dropped (logged, counted): its connection is reset, so what it left unread is freed
  at once, in this process and in the kernel, and the others never wait for it;
* a malformed message is answered with ``error`` and skipped; a message left open for
  ``partial_timeout`` seconds is discarded with an ``error``; a connection that neither registered
  nor subscribed and sent nothing for ``idle_timeout`` seconds is closed;
* with a ``secret`` or per-agent ``credentials`` (name → password) every connection must pass the
  challenge described in :mod:`.auth` first; a connection authenticated by its own credentials
  speaks only as that name (its ``:sender`` is set to it, it may register no other); binding beyond
  loopback without either is refused unless ``allow_insecure=True``;
* with an ``ssl`` context (:class:`ssl.SSLContext`, server side) the server speaks TLS only.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import ipaddress
import itertools
import logging
import socket
import ssl
import struct
import threading
from collections.abc import Coroutine, Mapping
from dataclasses import dataclass, replace
from typing import Any

from . import auth
from .bridge import ContextBridge
from .errors import KqmlError, KqmlSyntaxError, MalformedMessage, SerializeError
from .facilitator import Facilitator
from .message import Performative
from .provider import ContextProvider
from .syntax import DEFAULT_MAX_DEPTH, DEFAULT_MAX_MESSAGE_BYTES, KString, Parser

__all__ = ["Connection", "KqmlServer", "KqmlServerThread", "ServerConfig", "ServerStats"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 6200


@dataclass(frozen=True)
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    name: str = "facilitator"
    bridge_name: str = "context-manager"
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    max_depth: int = DEFAULT_MAX_DEPTH
    send_buffer_limit: int = 8 << 20
    idle_timeout: float | None = 600.0
    partial_timeout: float | None = 10.0
    secret: str | None = None
    credentials: Mapping[str, str] | None = None
    """Per-agent passwords by name: a client authenticates as one of them (``:user``) with its own."""
    ssl: ssl.SSLContext | None = None
    """Serve TLS with this (server-side) context."""
    allow_insecure: bool = False
    read_chunk: int = 1 << 16
    max_subscriptions: int = 10_000


@dataclass
class ServerStats:
    connections: int = 0
    open_connections: int = 0
    messages_in: int = 0
    syntax_errors: int = 0
    malformed: int = 0
    dropped_slow: int = 0
    idle_closed: int = 0
    partial_discarded: int = 0
    auth_failures: int = 0


def _is_loopback(host: str) -> bool:
    if host in ("localhost", ""):
        return host == "localhost"
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _reply_with_of(expr: Any) -> Any:
    """The :reply-with of a list that failed validation, if it has a usable one."""
    if type(expr) is tuple:
        for i in range(1, len(expr) - 1):
            key = expr[i]
            if type(key) is str and key.lower() == ":reply-with":
                value = expr[i + 1]
                if isinstance(value, str | int) and not isinstance(value, bool):
                    return value
    return None


class Connection:
    """One TCP peer of the server (the facilitator's :class:`~.facilitator.Peer`)."""

    def __init__(self, server: KqmlServer, ident: int, writer: asyncio.StreamWriter) -> None:
        self._server = server
        self._writer = writer
        self._transport = writer.transport
        self.ident = ident
        self.name = f"anonymous-{ident}"
        self.registered: set[str] = set()
        self.authenticated = server.config.secret is None and server.config.credentials is None
        self.identity: str | None = None
        """The name this connection authenticated as with its own credentials (it speaks only as that)."""
        self.nonce = ""
        self.peer_address = writer.get_extra_info("peername")
        self._closed = False
        self.bytes_out = 0

    @property
    def closed(self) -> bool:
        return self._closed or self._transport.is_closing()

    def send_bytes(self, data: bytes) -> bool:
        if self.closed:
            return False
        transport = self._transport
        if transport.get_write_buffer_size() + len(data) > self._server.config.send_buffer_limit:
            self._drop_slow()
            return False
        transport.write(data)
        self.bytes_out += len(data)
        return True

    def send_message(self, message: Performative) -> bool:
        try:
            data = message.encode()
        except SerializeError as exc:
            log.warning("cannot serialize a %s for %s: %s", message.verb, self.name, exc)
            error = Performative("error", [(":sender", self._server.config.name), (":receiver", self.name)])
            in_reply_to = message.get("in-reply-to")
            if in_reply_to is not None:
                error.set("in-reply-to", in_reply_to)
            error.set("comment", KString(f"the answer could not be written as KQML: {exc}"))
            data = error.encode()
        return self.send_bytes(data)

    def _drop_slow(self) -> None:
        self._server.stats.dropped_slow += 1
        log.warning(
            "dropping %s (%s): %d bytes unsent, past the %d-byte send limit; its connection is reset",
            self.name,
            self.peer_address,
            self._transport.get_write_buffer_size(),
            self._server.config.send_buffer_limit,
        )
        self.abort()

    def close(self) -> None:
        """Close after the unsent bytes are written (a peer that reads gets everything sent before)."""
        if not self._closed:
            self._closed = True
            self._transport.close()

    def abort(self) -> None:
        """Close now and free the unsent bytes, ours and the kernel's: the peer gets a reset (RST).

        A peer that does not read would otherwise hold them for as long as it keeps its end open.
        """
        self._closed = True
        sock = self._transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self._transport.abort()

    @property
    def idle_exempt(self) -> bool:
        """Registered agents and subscribers may stay quiet as long as they like."""
        bridge = self._server.bridge
        return (
            bool(self.registered)
            or (bridge is not None and bridge.has_subscriptions(self))
            or self._server.facilitator.watches(self)
        )


class KqmlServer:
    """``async with KqmlServer(provider, port=6200) as server:`` serves until the block ends."""

    def __init__(
        self, provider: ContextProvider | None = None, config: ServerConfig | None = None, **overrides: Any
    ) -> None:
        self.config = replace(config or ServerConfig(), **overrides)
        unauthenticated = self.config.secret is None and self.config.credentials is None
        if not _is_loopback(self.config.host) and unauthenticated and not self.config.allow_insecure:
            raise KqmlError(
                f"refusing to listen on {self.config.host!r} without a shared secret or per-agent credentials; "
                "set secret=... or credentials=... (or allow_insecure=True on a trusted network)"
            )
        self.bridge = (
            ContextBridge(provider, name=self.config.bridge_name, max_subscriptions=self.config.max_subscriptions)
            if provider is not None
            else None
        )
        self.facilitator = Facilitator(self.bridge, name=self.config.name, bridge_name=self.config.bridge_name)
        self.stats = ServerStats()
        self._server: asyncio.Server | None = None
        self._connections: set[Connection] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self._ids = itertools.count(1)

    # ------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        if self.bridge is not None:
            self.bridge.start()
        try:
            self._server = await asyncio.start_server(
                self._serve, self.config.host, self.config.port, limit=self.config.read_chunk * 4, ssl=self.config.ssl
            )
        except OSError:
            if self.bridge is not None:
                await self.bridge.close()
            raise
        log.info(
            "KQML facilitator listening on %s:%d%s", self.config.host, self.port, " (TLS)" if self.config.ssl else ""
        )

    @property
    def port(self) -> int:
        if self._server is None or not self._server.sockets:
            return self.config.port
        return self._server.sockets[0].getsockname()[1]

    async def serve_forever(self) -> None:
        if self._server is None:
            await self.start()
        assert self._server is not None
        await self._server.serve_forever()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
        for connection in list(self._connections):
            connection.close()
        if self._tasks:
            _, late = await asyncio.wait(list(self._tasks), timeout=1.0)
            for task in late:
                task.cancel()
            await asyncio.gather(*late, return_exceptions=True)
        if self._server is not None:
            with contextlib.suppress(Exception):
                await self._server.wait_closed()
            self._server = None
        if self.bridge is not None:
            await self.bridge.close()

    async def __aenter__(self) -> KqmlServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # ------------------------------------------------------------ one connection

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        connection = Connection(self, next(self._ids), writer)
        self._connections.add(connection)
        self.stats.connections += 1
        self.stats.open_connections += 1
        self.facilitator.attached(connection)
        try:
            if not connection.authenticated:
                connection.nonce = auth.new_nonce()
                connection.send_message(auth.challenge(self.config.name, connection.nonce))
            await self._read_loop(connection, reader)
        except (ConnectionError, asyncio.IncompleteReadError, ssl.SSLError) as exc:
            log.debug("connection %s lost: %s", connection.name, exc)
        except asyncio.CancelledError:
            pass  # the server is closing; ending quietly keeps asyncio's stream callback silent
        except Exception:
            log.exception("connection %s failed", connection.name)
        finally:
            self.stats.open_connections -= 1
            self._connections.discard(connection)
            self.facilitator.disconnected(connection)
            connection.close()
            self._tasks.discard(task)

    def _timeout_for(self, connection: Connection, parser: Parser) -> tuple[float | None, str]:
        if parser.pending and self.config.partial_timeout is not None:
            return self.config.partial_timeout, "partial"
        if self.config.idle_timeout is not None and not connection.idle_exempt:
            return self.config.idle_timeout, "idle"
        return None, ""

    async def _read_loop(self, connection: Connection, reader: asyncio.StreamReader) -> None:
        parser = Parser(max_message_bytes=self.config.max_message_bytes, max_depth=self.config.max_depth)
        chunk = self.config.read_chunk
        while not connection.closed:
            timeout, why = self._timeout_for(connection, parser)
            try:
                async with asyncio.timeout(timeout):
                    data = await reader.read(chunk)
            except TimeoutError:
                if why == "partial":
                    self.stats.partial_discarded += 1
                    parser.reset()
                    self.facilitator.error(
                        connection, None, f"incomplete message discarded after {timeout:g} s without its end"
                    )
                    continue
                self.stats.idle_closed += 1
                self.facilitator.error(connection, None, f"idle for {timeout:g} s: closing")
                return
            if not data:
                return
            for item, raw in parser.feed_raw(data):
                if connection.closed:
                    return
                await self._handle(connection, item, raw)

    async def _handle(self, connection: Connection, item: Any, raw: bytes = b"") -> None:
        if isinstance(item, KqmlSyntaxError):
            self.stats.syntax_errors += 1
            log.debug("syntax error from %s: %s", connection.name, item)
            if not connection.authenticated:
                self._refuse(connection, "authentication required")
                return
            self.facilitator.error(connection, None, f"syntax error: {item}")
            return
        self.stats.messages_in += 1
        try:
            message = Performative.from_expr(item, raw=raw or None)
        except MalformedMessage as exc:
            self.stats.malformed += 1
            if not connection.authenticated:
                self._refuse(connection, "authentication required")
                return
            request = Performative("error")
            reply_with = _reply_with_of(item)
            if reply_with is not None:
                request.set("reply-with", reply_with)
            self.facilitator.error(connection, request, f"malformed message: {exc}")
            return
        if not connection.authenticated:
            self._authenticate(connection, message)
            return
        if connection.identity is not None and not self._as_identity(connection, message):
            return
        try:
            await self.facilitator.dispatch(message, connection)
        except Exception as exc:  # one message's failure must not end the connection or the server
            log.exception("failed to handle %s from %s", message.verb, connection.name)
            self.facilitator.error(connection, message, f"internal error handling {message.verb}: {type(exc).__name__}")

    def _authenticate(self, connection: Connection, message: Performative) -> None:
        if message.name != "authenticate":
            self._refuse(connection, "authentication required: answer the challenge with authenticate first")
            return
        user = message.gets("user")
        credentials = self.config.credentials or {}
        if user:
            secret = credentials.get(user)
        elif self.config.secret is None:
            self._refuse(connection, "authentication failed: this facilitator takes per-agent credentials (:user)")
            return
        else:
            secret = self.config.secret
        if secret is None or not auth.verify(secret, connection.nonce, message.gets("digest") or ""):
            self._refuse(connection, f"authentication failed{f' for {user}' if user else ''}")
            return
        connection.authenticated = True
        connection.identity = user or None
        reply = Performative("reply", [(":sender", self.config.name), (":receiver", connection.name)])
        if message.get("reply-with") is not None:
            reply.set("in-reply-to", message.get("reply-with"))
        reply.set("content", "authenticated")
        connection.send_message(reply)

    def _as_identity(self, connection: Connection, message: Performative) -> bool:
        """Make a message of a connection with its own credentials speak as its identity; False if refused."""
        identity = connection.identity
        assert identity is not None
        if message.name in ("register", "unregister"):
            name = message.get("name", identity)
            if str(name).lower() != identity.lower():
                self.facilitator.error(
                    connection, message, f"{identity} may register only as {identity}, not as {name}"
                )
                return False
        message.set("sender", identity)
        return True

    def _refuse(self, connection: Connection, comment: str) -> None:
        self.stats.auth_failures += 1
        log.warning("refusing %s: %s", connection.peer_address, comment)
        self.facilitator.error(connection, None, comment)
        connection.close()


class KqmlServerThread:
    """A :class:`KqmlServer` on its own event-loop thread, for programs that are not asyncio.

    ``with KqmlServerThread(provider, port=6200) as server: ...`` starts it and stops it;
    :meth:`call` runs a coroutine on the server's loop and waits for its result.
    """

    def __init__(self, provider: ContextProvider | None = None, config: ServerConfig | None = None, **overrides: Any):
        self.server = KqmlServer(provider, config, **overrides)
        self.loop = asyncio.new_event_loop()
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return self.server.port

    def start(self, timeout: float = 10.0) -> KqmlServerThread:
        started = concurrent.futures.Future[None]()

        def run() -> None:
            asyncio.set_event_loop(self.loop)
            try:
                self.loop.run_until_complete(self.server.start())
            except BaseException as exc:
                self.loop.close()
                started.set_exception(exc)
                return
            started.set_result(None)
            self.loop.run_forever()

        self._thread = threading.Thread(target=run, name="kqml-server", daemon=True)
        self._thread.start()
        started.result(timeout)
        return self

    def call(self, coro: Coroutine[Any, Any, Any], timeout: float = 10.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self, timeout: float = 10.0) -> None:
        if self._thread is None:
            return
        if self._thread.is_alive():
            self.call(self.server.close(), timeout)
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(timeout)
        self._thread = None
        if not self.loop.is_closed():
            self.loop.close()

    def __enter__(self) -> KqmlServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
