"""RDM6300 / EM4100 125 kHz readers (9600 baud 8N1, push: the reader repeats a frame while a tag is present)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, ClassVar

import serial

from roomsense.agents.runtime.devices.errors import ReaderSpecError
from roomsense.agents.runtime.devices.reader import ReaderDriver, read_some
from roomsense.protocol.frames.rdm6300 import BAUD, Rdm6300Frame, Rdm6300Parser
from roomsense.protocol.messages import TagRead


class Rdm6300Reader(ReaderDriver):
    """A read is the latest frame seen: what is buffered since the last scan, else the first frame within the timeout.

    Each scan first drains everything the port holds, so a frame is never older than the previous scan.
    A frame cut short at the end of a scan stays pending and completes (or is counted as truncated)
    in the next one.

    Genuine modules repeat the frame while the tag stays; some clones send it once per arrival.
    ``hold_ms`` keeps a tag present for that long after its last frame (0: only fresh frames count).
    """

    driver_name = "rdm6300"
    default_baud = BAUD
    option_types: ClassVar[Mapping[str, type]] = {"hold_ms": float}

    def __init__(self, url: str, *, hold_ms: float = 0.0, **kwargs: Any) -> None:
        if hold_ms < 0:
            raise ReaderSpecError(f"hold_ms {hold_ms} must be >= 0", reader=kwargs.get("reader_id", ""))
        self.hold = hold_ms / 1000.0
        self._held: tuple[float, str] | None = None
        super().__init__(url, **kwargs)

    def _on_open(self, port: serial.SerialBase) -> None:
        super()._on_open(port)
        self._parser = Rdm6300Parser()

    def _scan(self, port: serial.SerialBase, timeout: float) -> TagRead | None:
        deadline = time.monotonic() + timeout
        latest: Rdm6300Frame | None = None
        while True:
            chunk = read_some(port, 0.0)
            if not chunk:
                if latest is not None:
                    break
                chunk = read_some(port, deadline - time.monotonic())
                if not chunk:
                    break
            latest = self._consume(chunk) or latest
            if latest is not None and time.monotonic() >= deadline:
                break
        now = time.monotonic()
        if latest is not None:
            self._held = (now, latest.uid)
            return self._tag_read(latest.uid)
        if self._held is not None and now - self._held[0] <= self.hold:
            return self._tag_read(self._held[1])
        return None

    def _consume(self, chunk: bytes) -> Rdm6300Frame | None:
        latest = None
        for item in self._parser.feed(chunk):
            if isinstance(item, Rdm6300Frame):
                self.stats.frames_ok += 1
                latest = item
            else:
                self._count_reject(item)
        return latest
