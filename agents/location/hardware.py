"""A terminal whose reader is a real driver: the distinct tags it reads within one scan period.

The spec is any reader spec :func:`roomsense.agents.readers.open_reader` accepts (``rdm6300:///dev/ttyUSB0``,
``feig://…``, a pyserial URL). Tag ids are the UIDs the reader reports, so the terminal's grid lists
them in its CSV ``file`` (``tag,x,y``). RSS is passed on when the driver reports it; without it the
location server falls back to the simple average (flagged ``fallback:sa``).
"""

from __future__ import annotations

import logging
import time

from roomsense.agents.readers import ReaderError, open_reader
from roomsense.protocol.location.config import TerminalConfig
from roomsense.protocol.messages import DetectedTag, TagList

log = logging.getLogger(__name__)


class ReaderTerminal:
    """Collects a driver's reads over ``window_s`` seconds per scan; a failing port is reopened next scan."""

    def __init__(self, terminal: TerminalConfig, spec: str, *, window_s: float | None = None) -> None:
        self.terminal = terminal
        self.spec = spec
        self.window_s = window_s if window_s is not None else 0.8 / terminal.sim.scan_hz
        self.driver = open_reader(spec, reader_id=terminal.id, lazy=True)
        self.failures = 0

    def step(self, dt: float) -> None:
        """A real terminal moves by itself."""
        return None

    def read_window(self) -> dict[str, float | None]:
        """UID -> strongest RSS (or None) of what the reader saw during one window."""
        seen: dict[str, float | None] = {}
        deadline = time.monotonic() + self.window_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                if not self.driver.is_open:
                    self.driver.reopen()
                read = self.driver.scan(min(left, 0.1))
            except ReaderError as exc:
                self.failures += 1
                log.warning("terminal %s: reader %s: %s", self.terminal.id, self.spec, exc)
                break
            if read is None or not read.uid:
                continue
            previous = seen.get(read.uid)
            if read.uid not in seen or (read.rss is not None and (previous is None or read.rss > previous)):
                seen[read.uid] = read.rss
        return seen

    def scan(self, seq: int, now: float, hlc: str = "") -> TagList:
        tags = tuple(DetectedTag(tag=uid, rss=rss) for uid, rss in self.read_window().items())
        return TagList(terminal=self.terminal.id, seq=seq, time=now, tags=tags, hlc=hlc)

    def close(self) -> None:
        self.driver.close()
