"""``sim://``: a reader whose reads come from a callable (the carpet simulator), no port involved."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import msgspec
import serial

from roomsense.agents.runtime.devices.errors import ReaderDisconnected, ReaderSpecError
from roomsense.agents.runtime.devices.reader import ReaderDriver
from roomsense.protocol.messages import CarpetCell, TagRead

ReadSource = Callable[[], TagRead | None]


class SimReader(ReaderDriver):
    """Each scan calls ``source()`` once. ``close()``/``reopen()`` behave like a real port's."""

    driver_name = "sim"

    def __init__(
        self,
        url: str = "",
        *,
        reader_id: str,
        source: ReadSource | None = None,
        tag_map: Mapping[str, CarpetCell] | None = None,
        carpet: str = "",
        baud: int | None = None,
        lazy: bool = False,
    ) -> None:
        if source is None:
            raise ReaderSpecError(
                "a sim:// reader needs a source (a callable returning TagRead | None)", reader=reader_id
            )
        self.source = source
        self._sim_open = False
        super().__init__(url, reader_id=reader_id, tag_map=tag_map, carpet=carpet, baud=baud, lazy=lazy)

    @property
    def is_open(self) -> bool:
        return self._sim_open

    def _open(self) -> None:
        self._sim_open = True

    def _drop_port(self) -> None:
        self._sim_open = False

    def scan(self, timeout: float) -> TagRead | None:
        with self._lock:
            if not self._sim_open:
                raise ReaderDisconnected("sim:// reader is closed (call reopen())", reader=self.reader_id)
            self.stats.scans += 1
            read = self._scan(None, timeout)
            if read is None:
                self.stats.no_tag += 1
            return read

    def _scan(self, port: serial.SerialBase | None, timeout: float) -> TagRead | None:
        read = self.source()
        if read is None:
            return None
        self.stats.frames_ok += 1
        if read.reader != self.reader_id:
            read = msgspec.structs.replace(read, reader=self.reader_id)
        if read.cell is None and read.uid:
            read = msgspec.structs.replace(read, cell=self._tag_read(read.uid).cell)
        return read
