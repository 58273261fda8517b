"""The PC side of a master circuit: write a tile's address byte, read its W-byte answer.

The driver is the ``master`` driver of the device registry: ``master:///dev/ttyUSB0``,
``master:socket://host:port?baud=38400`` (see :mod:`roomsense.agents.runtime.devices`). It opens
a pyserial URL or device path, never a port object, so the same code runs against a USB-UART
adapter, ``socket://`` or a pty driven by the simulated master. Every failure is a typed
:class:`~.errors.MasterError` subclass, counted in :class:`MasterStats`; after a timeout or a
garbled frame the driver drains the line so a late answer cannot shift the next one.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import serial

from roomsense.agents.runtime.devices import DeviceContext, DeviceSpec
from roomsense.protocol.floor.config import FloorConfig, MasterConfig
from roomsense.protocol.floor.frame import (
    ErrorCode,
    MasterFrameError,
    TileReading,
    check_w,
    decode_reply,
    encode_request,
)

from .errors import MasterDisconnected, MasterGarbled, MasterTimeout

log = logging.getLogger(__name__)

WARN_EVERY_S = 5.0


@dataclass(slots=True)
class MasterStats:
    polls: int = 0
    tags: int = 0
    empty: int = 0
    error_frames: Counter[str] = field(default_factory=Counter)
    timeouts: int = 0
    garbled: int = 0
    disconnects: int = 0

    @property
    def failures(self) -> int:
        return sum(self.error_frames.values()) + self.timeouts + self.garbled

    def as_dict(self) -> dict[str, object]:
        return {
            "polls": self.polls,
            "tags": self.tags,
            "empty": self.empty,
            "error_frames": dict(self.error_frames),
            "timeouts": self.timeouts,
            "garbled": self.garbled,
            "disconnects": self.disconnects,
        }


class MasterDriver:
    """One master circuit on one serial line. Not thread-safe: one scanning thread owns it.

    The port is opened at once (a failure is :class:`~.errors.MasterDisconnected`) unless
    ``lazy``; :meth:`open` opens it (again) after a failure closed it.
    """

    driver_name: ClassVar[str] = "master"
    needs_port: ClassVar[bool] = True
    default_baud: ClassVar[int] = 38400
    option_types: ClassVar[Mapping[str, type]] = {}
    """Spec options besides the common ``baud`` and ``lazy``: none."""

    def __init__(
        self,
        url: str,
        *,
        master_id: str = "master",
        w: int = 13,
        baud: int = 38400,
        timeout_s: float = 0.05,
        lazy: bool = False,
    ) -> None:
        self.url = url
        self.master_id = master_id
        self.w = check_w(w)
        self.baud = baud
        self._timeout_s = timeout_s
        self.stats = MasterStats()
        self._port: serial.SerialBase | None = None
        self._warned_at = -WARN_EVERY_S
        if not lazy:
            self.open()

    @classmethod
    def from_spec(
        cls, spec: DeviceSpec, context: DeviceContext, *, baud: int | None = None, lazy: bool = False
    ) -> MasterDriver:
        """The driver for ``master:<url>``: W and the poll timeout from the floor (``context.owner``), if given.

        The baud rate is the spec's, else the master's (``context.config``), else 38400.
        """
        floor = context.owner if isinstance(context.owner, FloorConfig) else None
        master = context.config if isinstance(context.config, MasterConfig) else None
        baud = baud or (master.baud if master is not None else cls.default_baud)
        if floor is None:
            return cls(spec.url, master_id=context.name, baud=baud, lazy=lazy)
        return cls(
            spec.url, master_id=context.name, w=floor.w, baud=baud, timeout_s=floor.poll_timeout_s(baud), lazy=lazy
        )

    @property
    def timeout_s(self) -> float:
        """How long one poll waits for the W bytes of its answer."""
        return self._timeout_s

    @timeout_s.setter
    def timeout_s(self, seconds: float) -> None:
        self._timeout_s = seconds
        if self._port is not None:
            self._port.timeout = seconds

    # ------------------------------------------------------------ lifetime

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> MasterDriver:
        """Open the port unless it is open; :class:`~.errors.MasterDisconnected` when it cannot be."""
        if self._port is not None:
            return self
        try:
            self._port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=self.timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.stats.disconnects += 1
            raise MasterDisconnected(f"cannot open {self.url!r}: {exc}", master=self.master_id) from exc
        self._port.reset_input_buffer()
        return self

    def close(self) -> None:
        """Close the port (the driver is done with the device)."""
        self._drop_port()

    def _drop_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                log.debug("master %s: port already gone on close", self.master_id)

    def __enter__(self) -> MasterDriver:
        return self.open()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ polling

    def poll(self, tile: int) -> TileReading:
        """Ask ``tile`` for its reading. A master's error frame is a reading (``reading.error``), not an exception."""
        port = self._port
        if port is None:
            raise MasterDisconnected("port is not open", master=self.master_id, tile=tile)
        self.stats.polls += 1
        try:
            port.write(encode_request(tile))
            frame = port.read(self.w)
        except (serial.SerialException, OSError) as exc:
            self.stats.disconnects += 1
            self._drop_port()
            raise MasterDisconnected(f"serial I/O failed: {exc}", master=self.master_id, tile=tile) from exc
        if len(frame) < self.w:
            self.stats.timeouts += 1
            self._drain()
            raise MasterTimeout(
                f"{len(frame)} of {self.w} bytes within {self.timeout_s * 1e3:.1f} ms", master=self.master_id, tile=tile
            )
        try:
            reading = decode_reply(frame, tile=tile, w=self.w)
        except MasterFrameError as exc:
            self.stats.garbled += 1
            self._drain()
            raise MasterGarbled(str(exc), master=self.master_id, tile=tile, data=exc.frame) from exc
        if reading.error is not None:
            self.stats.error_frames[reading.error.name] += 1
        elif reading.tag is not None:
            self.stats.tags += 1
        else:
            self.stats.empty += 1
        return reading

    def poll_safe(self, tile: int) -> TileReading:
        """:meth:`poll`, with failures turned into error readings (``TIMEOUT``/``GARBLED``/``DISCONNECTED``)."""
        try:
            return self.poll(tile)
        except MasterTimeout as exc:
            self._note(exc)
            return TileReading(tile, error=ErrorCode.TIMEOUT)
        except MasterGarbled as exc:
            self._note(exc)
            return TileReading(tile, error=ErrorCode.GARBLED)
        except MasterDisconnected as exc:
            self._note(exc)
            return TileReading(tile, error=ErrorCode.DISCONNECTED)

    def _note(self, exc: Exception) -> None:
        """Each failure at DEBUG; a WARNING with the totals at most every :data:`WARN_EVERY_S` per master."""
        log.debug("%s", exc)
        now = time.monotonic()
        if now - self._warned_at >= WARN_EVERY_S:
            self._warned_at = now
            stats = self.stats
            log.warning(
                "%s (so far: %d timeouts, %d garbled frames, %d disconnects in %d polls)",
                exc,
                stats.timeouts,
                stats.garbled,
                stats.disconnects,
                stats.polls,
            )

    def scan(self, tiles: Sequence[int]) -> list[TileReading]:
        """Poll ``tiles`` in turn (the paper's reference model); never raises for one tile's failure."""
        return [self.poll_safe(tile) for tile in tiles]

    def _drain(self) -> None:
        """Discard late bytes until the line has been quiet for two frame times."""
        port = self._port
        if port is None:
            return
        quiet_s = max(0.002, 2 * 10 * self.w / self.baud)
        deadline = time.monotonic() + max(0.05, 10 * quiet_s)
        try:
            port.reset_input_buffer()
            previous_timeout = port.timeout
            port.timeout = quiet_s
            try:
                while time.monotonic() < deadline and port.read(64):
                    continue
            finally:
                port.timeout = previous_timeout
        except (serial.SerialException, OSError) as exc:
            self.stats.disconnects += 1
            self._drop_port()
            raise MasterDisconnected(f"serial I/O failed while resynchronising: {exc}", master=self.master_id) from exc
