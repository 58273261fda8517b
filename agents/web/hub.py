"""Samples from Zenoh to every open page: decoded on the agent's worker, sent in batches on the server's loop.

The worker thread decodes each sample into its message (garbage is counted and dropped: the page only
ever gets messages that passed the protocol's schema) and hands a batch to :meth:`Hub.publish`, which
wakes the asyncio loop once per batch. Each page has a bounded queue of its own: a page that cannot keep
up is closed with a reason (it reconnects and starts again from a fresh snapshot) and never holds the
others back.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
from aiohttp import WSCloseCode, web

log = logging.getLogger(__name__)

CLIENT_QUEUE = 256
"""Messages waiting for one page before it is dropped as too slow."""

_encoder = msgspec.json.Encoder()


@dataclass(eq=False)
class Client:
    """One open page's WebSocket and what waits for it."""

    ws: web.WebSocketResponse
    queue: asyncio.Queue[bytes | None] = field(default_factory=lambda: asyncio.Queue(CLIENT_QUEUE))
    dropped: bool = False

    def offer(self, data: bytes) -> bool:
        """Queue ``data``; ``False`` when the page is too far behind (it is then closed)."""
        if self.dropped:
            return False
        try:
            self.queue.put_nowait(data)
        except asyncio.QueueFull:
            self.dropped = True
            return False
        return True

    async def pump(self) -> None:
        """Send what is queued, in order, until the page goes or is dropped."""
        while True:
            data = await self.queue.get()
            if data is None or self.ws.closed:
                return
            await self.ws.send_str(data.decode())


class Hub:
    """Fans batches of live messages out to every page; lives on the web server's event loop."""

    def __init__(self) -> None:
        self.loop: asyncio.AbstractEventLoop | None = None
        self.clients: set[Client] = set()
        self._pending: list[Any] = []
        self._lock = threading.Lock()
        self._scheduled = False
        self._closing: set[asyncio.Future[Any]] = set()
        self.sent = 0
        self.slow = 0
        self.last_sample = 0.0

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop

    # ---------------------------------------------------------------- from the worker thread

    def publish(self, items: list[Any]) -> None:
        """Hand ``items`` (JSON-encodable) to every page; called from any thread."""
        if not items:
            return
        self.last_sample = time.time()
        loop = self.loop
        with self._lock:
            self._pending.extend(items)
            if self._scheduled or loop is None:
                return
            self._scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop is closing
            loop.call_soon_threadsafe(self._flush)

    # ---------------------------------------------------------------- on the loop

    def _flush(self) -> None:
        with self._lock:
            items, self._pending = self._pending, []
            self._scheduled = False
        if items and self.clients:
            self.broadcast({"type": "live", "items": items})

    def broadcast(self, message: Any) -> None:
        data = _encoder.encode(message)
        for client in list(self.clients):
            if client.offer(data):
                self.sent += 1
            else:
                self.slow += 1
                self.clients.discard(client)
                log.warning("a page could not keep up (%d messages waiting): closing its stream", CLIENT_QUEUE)
                closing = asyncio.ensure_future(
                    client.ws.close(code=WSCloseCode.TRY_AGAIN_LATER, message=b"too slow: reload to catch up")
                )
                self._closing.add(closing)
                closing.add_done_callback(self._closing.discard)

    def add(self, client: Client) -> None:
        self.clients.add(client)

    def remove(self, client: Client) -> None:
        self.clients.discard(client)
        with contextlib.suppress(asyncio.QueueFull):
            client.queue.put_nowait(None)
