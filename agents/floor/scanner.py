"""One master circuit as the floor agent scans it: its driver, its tiles, and reopening a lost port."""

from __future__ import annotations

import logging
import time

from roomsense.protocol.floor.config import MasterConfig
from roomsense.protocol.floor.frame import ErrorCode, TileReading

from .errors import MasterDisconnected
from .master import MasterDriver

log = logging.getLogger(__name__)

FIRST_RETRY_S = 0.1
LAST_RETRY_S = 5.0


class MasterScanner:
    """Polls one master's tiles; while its port is down they read DISCONNECTED and the port is retried with backoff."""

    def __init__(self, config: MasterConfig, spec: str, driver: MasterDriver) -> None:
        self.config = config
        self.spec = spec
        self.driver = driver
        self.tiles = tuple(config.tiles)
        self._retry_at = 0.0
        self._backoff = FIRST_RETRY_S

    def scan(self) -> list[TileReading]:
        if not self.driver.is_open and not self._reopen():
            return [TileReading(tile, error=ErrorCode.DISCONNECTED) for tile in self.tiles]
        return self.driver.scan(self.tiles)

    def _reopen(self) -> bool:
        now = time.monotonic()
        if now < self._retry_at:
            return False
        try:
            self.driver.open()
        except MasterDisconnected as exc:
            self._retry_at = now + self._backoff
            self._backoff = min(self._backoff * 2, LAST_RETRY_S)
            log.warning("%s (retry in %.1f s)", exc, self._backoff)
            return False
        self._backoff = FIRST_RETRY_S
        log.info("master %s: open on %s", self.config.id, self.driver.url)
        return True

    def close(self) -> None:
        self.driver.close()
