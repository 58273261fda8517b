"""Report context events as KQML tells over TCP: the carpet paper's original transport.

``KqmlReporter(host, port, name).report(("pose", "stand", 42.75, 35.6, 90.0))`` queues
``(tell :sender stand :receiver context-manager :content (pose stand 42.75 35.6 90.0))`` and
returns at once. A background thread connects (registering ``name``), sends, reconnects with
exponential backoff when the facilitator goes away, and reads and logs the facilitator's
``error`` answers. The queue is bounded: when it is full the oldest report is dropped and
counted (:attr:`KqmlReporter.dropped`), so a dead facilitator never blocks an object agent.

``secret`` answers the facilitator's challenge (with ``user``: that agent's own password); ``ssl_context``
(a client :class:`ssl.SSLContext`) speaks TLS, checking the facilitator's certificate for ``server_hostname``
(default: ``host``).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import select
import socket
import ssl
import threading
import time
from typing import Any

from . import auth
from .errors import AuthenticationFailed, KqmlSyntaxError, MalformedMessage, SerializeError, TransportError
from .message import Performative
from .syntax import Parser, dumps

__all__ = ["KqmlReporter"]

log = logging.getLogger(__name__)


class KqmlReporter:
    """A fire-and-forget KQML tell sender with its own thread; ``close()`` flushes for up to ``timeout``."""

    def __init__(
        self,
        host: str,
        port: int,
        name: str,
        *,
        receiver: str = "context-manager",
        queue_limit: int = 1000,
        secret: str | None = None,
        user: str | None = None,
        ssl_context: ssl.SSLContext | None = None,
        server_hostname: str | None = None,
        connect_timeout: float = 2.0,
        backoff_initial: float = 0.1,
        backoff_max: float = 5.0,
    ) -> None:
        self.host = host
        self.port = port
        self.name = name
        self.receiver = receiver
        self.secret = secret
        self.user = user
        self.ssl_context = ssl_context
        self.server_hostname = server_hostname
        self.connect_timeout = connect_timeout
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self._queue: collections.deque[bytes] = collections.deque(maxlen=queue_limit)
        self._cond = threading.Condition()
        self._stop = False
        self._flush_deadline = 0.0
        self._in_flight = 0
        self.sent = 0
        self.dropped = 0
        self.rejected = 0
        self.connects = 0
        self.errors_received = 0
        self.last_error = ""
        self._thread = threading.Thread(target=self._run, name=f"kqml-reporter-{name}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ caller side

    def report(self, fact: tuple[Any, ...]) -> bool:
        """Queue one fact as a tell; never blocks on the network.

        Returns False (and counts it in :attr:`rejected`, with a log line) for a fact with no
        KQML form, such as one holding a NaN, or after :meth:`close`.
        """
        message = Performative(
            "tell", [(":sender", self.name), (":receiver", self.receiver), (":content", tuple(fact))]
        )
        try:
            data = message.encode()
        except SerializeError as exc:
            self.rejected += 1
            log.warning("KQML reporter %s cannot send %r: %s", self.name, fact, exc)
            return False
        with self._cond:
            if self._stop:
                return False
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append(data)
            self._cond.notify()
        return True

    @property
    def pending(self) -> int:
        """Reports not yet written to a socket (queued, or in a batch being sent)."""
        return len(self._queue) + self._in_flight

    def close(self, timeout: float = 2.0) -> None:
        """Send what is queued (waiting at most ``timeout`` seconds), then stop the thread."""
        with self._cond:
            self._flush_deadline = time.monotonic() + timeout
            self._stop = True
            self._cond.notify()
        self._thread.join(timeout + self.connect_timeout + 1.0)

    def __enter__(self) -> KqmlReporter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ thread side

    def _connect(self) -> socket.socket:
        sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self.ssl_context is not None:
            try:
                sock = self.ssl_context.wrap_socket(sock, server_hostname=self.server_hostname or self.host)
            except BaseException:
                sock.close()
                raise
        parser = Parser()
        if self.secret is not None:
            challenge = self._read_message(sock, parser)
            if challenge is None or challenge.name != "challenge":
                raise AuthenticationFailed("facilitator sent no challenge")
            sock.sendall(auth.answer(challenge, self.secret, user=self.user).encode())
            reply = self._read_message(sock, parser)
            if reply is None or reply.name != "reply":
                raise AuthenticationFailed(f"authentication refused: {reply}")
        sock.sendall(Performative("register", [(":name", self.name), (":sender", self.name)]).encode())
        sock.setblocking(False)
        self._parser = parser
        self.connects += 1
        return sock

    def _read_message(self, sock: socket.socket, parser: Parser) -> Performative | None:
        while True:
            data = sock.recv(65536)
            if not data:
                return None
            for item in parser.feed(data):
                if not isinstance(item, KqmlSyntaxError):
                    try:
                        return Performative.from_expr(item)
                    except MalformedMessage:
                        continue

    def _drain_answers(self, sock: socket.socket) -> bool:
        """Read whatever the facilitator sent (errors are logged); False when it closed the connection."""
        while True:
            buffered = isinstance(sock, ssl.SSLSocket) and sock.pending() > 0  # TLS holds decrypted bytes select misses
            if not buffered:
                readable, _, _ = select.select([sock], [], [], 0)
                if not readable:
                    return True
            try:
                data = sock.recv(65536)
            except (BlockingIOError, ssl.SSLWantReadError, ssl.SSLWantWriteError):
                return True
            if not data:
                return False
            for item in self._parser.feed(data):
                if isinstance(item, KqmlSyntaxError):
                    continue
                if type(item) is tuple and item and str(item[0]).lower() == "error":
                    self.errors_received += 1
                    self.last_error = dumps(item)
                    log.warning("facilitator refused a report from %s: %s", self.name, self.last_error)

    def _send(self, sock: socket.socket, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                sent = sock.send(view)
                view = view[sent:]
            except (BlockingIOError, ssl.SSLWantWriteError):
                select.select([], [sock], [], 0.5)
            except ssl.SSLWantReadError:
                select.select([sock], [], [], 0.5)

    def _requeue(self, batch: list[bytes]) -> None:
        """Put an unsent batch back in front of newer reports; what no longer fits is dropped (oldest first)."""
        if not batch:
            return
        with self._cond:
            newer = list(self._queue)
            self._queue.clear()
            keep = (batch + newer)[-self._queue.maxlen :] if self._queue.maxlen else batch + newer
            self.dropped += len(batch) + len(newer) - len(keep)
            self._queue.extend(keep)
            self._in_flight = 0

    def _run(self) -> None:
        sock: socket.socket | None = None
        delay = self.backoff_initial
        while True:
            with self._cond:
                while not self._queue and not self._stop:
                    self._cond.wait(0.5 if sock is not None else None)
                    if sock is not None:
                        break
                if self._stop and (not self._queue or time.monotonic() > self._flush_deadline):
                    break
                batch = list(self._queue)
                self._queue.clear()
                self._in_flight = len(batch)
            try:
                if sock is None:
                    sock = self._connect()
                    delay = self.backoff_initial
                if not self._drain_answers(sock):
                    raise TransportError("facilitator closed the connection")
                if batch:
                    self._send(sock, b"".join(batch))
                    self.sent += len(batch)
                    batch = []
                self._in_flight = 0
            except OSError as exc:
                self._requeue(batch)
                log.info("KQML reporter %s: %s; retrying in %.1f s", self.name, exc, delay)
                if sock is not None:
                    sock.close()
                    sock = None
                with self._cond:
                    if self._stop and time.monotonic() > self._flush_deadline:
                        break
                    self._cond.wait(delay)
                delay = min(delay * 2, self.backoff_max)
        if sock is not None:
            self._say_goodbye(sock)

    def _say_goodbye(self, sock: socket.socket) -> None:
        """Half-close and read what is left, so the facilitator sees every tell before the socket goes."""
        with contextlib.suppress(OSError):
            sock.setblocking(True)
            sock.shutdown(socket.SHUT_WR)
            sock.settimeout(0.5)
            while sock.recv(65536):
                continue
        sock.close()
