"""Runs the KQML server (facilitator + bridge) on an asyncio loop of its own thread inside an agent process."""

from __future__ import annotations

import asyncio
import logging
import threading
from typing import Any

from roomsense.kqml.provider import ContextProvider
from roomsense.kqml.server import KqmlServer

from .errors import ContextError

log = logging.getLogger(__name__)


class KqmlService:
    """``with KqmlService(provider, host=..., port=...) as service:`` serves KQML until the block ends."""

    def __init__(self, provider: ContextProvider, *, host: str = "127.0.0.1", port: int = 6200, **config: Any) -> None:
        self.provider = provider
        self.host = host
        self.requested_port = port
        self._config = config
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.port = port
        self.server: KqmlServer | None = None
        self._thread = threading.Thread(target=self._run, name="kqml", daemon=True)

    def start(self, timeout: float = 10.0) -> KqmlService:
        self._thread.start()
        if not self._ready.wait(timeout):
            raise ContextError(f"the KQML server on {self.host}:{self.requested_port} did not start in {timeout} s")
        if self._error is not None:
            raise ContextError(
                f"cannot serve KQML on {self.host}:{self.requested_port}: {self._error}"
            ) from self._error
        return self

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:
            self._error = exc
            self._ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        server = KqmlServer(self.provider, host=self.host, port=self.requested_port, **self._config)
        await server.start()
        self.server = server
        self.port = server.port
        self._ready.set()
        try:
            await self._stop.wait()
        finally:
            await server.close()

    def close(self, timeout: float = 5.0) -> None:
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:
                log.debug("the KQML loop is already closed")
        if self._thread.is_alive():
            self._thread.join(timeout)

    def __enter__(self) -> KqmlService:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()
