"""The reader driver base class: one serial port, one read attempt per :meth:`ReaderDriver.scan`.

A driver opens a pyserial URL with ``serial.serial_for_url``, so device paths (``/dev/ttyUSB0``,
``COM3``), ``loop://``, ``socket://host:port`` and ``rfc2217://host:port`` all work. Subclasses
implement :meth:`ReaderDriver._scan`; the base class owns the port, the counters, logging and the
translation of I/O failures into :class:`~.errors.ReaderDisconnected`. Drivers are opened by spec
through :func:`~.registry.open_device`, which calls :meth:`ReaderDriver.from_spec`.

Every reader also serves as a terminal's reader: :meth:`ReaderDriver.scan_tags` collects the
distinct tags it reads during a window.
"""

from __future__ import annotations

import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import serial

from roomsense.protocol.frames.reject import Reject
from roomsense.protocol.messages import CarpetCell, TagRead

from .errors import FrameError, ReaderDisconnected, ReaderError, ReaderSpecError
from .registry import DeviceContext, DeviceSpec

try:
    import termios
except ImportError:  # Windows
    termios = None  # type: ignore[assignment]

log = logging.getLogger("roomsense.readers")

PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError) + (
    (termios.error,) if termios is not None else ()
)
"""What a failing port raises: pyserial's errors, OS errors and (for termios calls on POSIX) termios.error."""

READ_SLICE_S = 0.01
"""The port's read timeout: the longest a blocking read waits before the driver checks its deadline."""
WARN_EVERY_S = 5.0
"""Bad frames are logged at DEBUG each; a WARNING with the totals at most this often per reader."""


@dataclass(slots=True)
class ReaderStats:
    """What a driver has seen since it was created (reopening keeps the counts)."""

    scans: int = 0
    frames_ok: int = 0
    bad_checksum: int = 0
    truncated: int = 0
    garbage_bytes: int = 0
    malformed: int = 0
    """Frames with a good checksum whose content made no sense (wrong command, bad tag memory, …)."""
    echoes: int = 0
    """Our own requests read back (RS-485 adapters and ``loop://`` echo what the host sends)."""
    timeouts: int = 0
    """Transactions a polled reader did not answer at all (push readers are silent without a tag: ``no_tag``)."""
    no_tag: int = 0
    """Scans that returned ``None``."""
    disconnects: int = 0
    reconnects: int = 0
    """Successful :meth:`ReaderDriver.reopen` calls."""

    @property
    def bad_frames(self) -> int:
        return self.bad_checksum + self.truncated + self.malformed

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class ReaderDriver(ABC):
    """Base class of every reader driver.

    ``tag_map`` maps UIDs (upper-case hex) to carpet cells; ``carpet`` names the carpet of cells that do
    not name one. ``lazy=True`` creates the driver without opening the port (the first :meth:`scan`
    then raises :class:`ReaderDisconnected` until :meth:`reopen` succeeds).
    """

    driver_name: ClassVar[str] = ""
    needs_port: ClassVar[bool] = True
    """Whether a spec must name a port (a simulated reader needs none)."""
    default_baud: ClassVar[int] = 9600
    option_types: ClassVar[Mapping[str, type]] = {}
    """Driver-specific options (besides ``baud``) and their types, as accepted in a spec's query."""
    serial_settings: ClassVar[Mapping[str, Any]] = {
        "bytesize": serial.EIGHTBITS,
        "parity": serial.PARITY_NONE,
        "stopbits": serial.STOPBITS_ONE,
    }

    def __init__(
        self,
        url: str,
        *,
        reader_id: str,
        tag_map: Mapping[str, CarpetCell] | None = None,
        carpet: str = "",
        baud: int | None = None,
        lazy: bool = False,
    ) -> None:
        self.url = url
        self.reader_id = reader_id
        self.tag_map = {uid.upper(): cell for uid, cell in (tag_map or {}).items()}
        self.carpet = carpet
        self.baud = baud or self.default_baud
        self.stats = ReaderStats()
        self._port: serial.SerialBase | None = None
        self._lock = threading.RLock()
        self._last_warning = 0.0
        self.window_failures = 0
        if not lazy:
            self._open()

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: DeviceContext, **options: Any) -> ReaderDriver:
        """The driver for a parsed spec (see :func:`~.registry.open_device`)."""
        return cls(spec.url, reader_id=context.name, tag_map=context.tag_map, carpet=context.carpet, **options)

    # ---------------------------------------------------------------- lifecycle

    @property
    def is_open(self) -> bool:
        return self._port is not None

    @property
    def port(self) -> serial.SerialBase:
        """The open pyserial port (``loop://`` tests write a device's bytes into it)."""
        if self._port is None:
            raise ReaderDisconnected("port is not open", reader=self.reader_id, url=self.url)
        return self._port

    def close(self) -> None:
        with self._lock:
            self._drop_port()

    def reopen(self) -> None:
        """Close (if open) and open the same URL again; raises :class:`ReaderDisconnected` if it is still gone."""
        with self._lock:
            self._drop_port()
            self._open()
            self.stats.reconnects += 1
            log.info("reader %s reopened %s", self.reader_id, self.url)

    def __enter__(self) -> ReaderDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "open" if self.is_open else "closed"
        return f"<{type(self).__name__} {self.reader_id} {self.url!r} {state}>"

    def _open(self) -> None:
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=READ_SLICE_S, **self.serial_settings)
        except (ValueError, KeyError) as exc:
            # KeyError: pyserial 3.5's loop:// formats its own "unknown option" message with a bad template.
            raise ReaderSpecError(
                f"cannot open {self.url!r}: bad URL or option ({exc!r})", reader=self.reader_id
            ) from None
        except PORT_ERRORS as exc:
            raise ReaderDisconnected(f"cannot open {self.url!r}: {exc}", reader=self.reader_id, url=self.url) from None
        self._port = port
        self._on_open(port)

    def _on_open(self, port: serial.SerialBase) -> None:
        """Called after every successful open: drops bytes from before it; drivers also reset their parsers."""
        port.reset_input_buffer()

    def _drop_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except PORT_ERRORS as exc:
                log.debug("reader %s: error closing %s: %s", self.reader_id, self.url, exc)

    # ---------------------------------------------------------------- scanning

    def scan(self, timeout: float) -> TagRead | None:
        """One read attempt: the tag under the antenna now, ``None`` when there is none.

        Raises :class:`ReaderDisconnected` when the port is gone (the driver is then closed and
        :meth:`reopen` may bring it back) and, for polled readers, :class:`~.errors.ReaderTimeout`
        when the reader did not answer at all. Bad frames are counted in :attr:`stats` and skipped.
        """
        with self._using_port() as port:
            self.stats.scans += 1
            read = self._scan(port, max(0.0, timeout))
            if read is None:
                self.stats.no_tag += 1
            return read

    @contextmanager
    def _using_port(self) -> Iterator[serial.SerialBase]:
        """Hold the driver's lock and its open port; a port failure closes it and raises ReaderDisconnected."""
        with self._lock:
            port = self._port
            if port is None:
                raise ReaderDisconnected(
                    f"{self.url!r} is not open (call reopen())", reader=self.reader_id, url=self.url
                )
            try:
                yield port
            except PORT_ERRORS as exc:
                self._drop_port()
                self.stats.disconnects += 1
                log.warning("reader %s: %s disconnected: %s", self.reader_id, self.url, exc)
                raise ReaderDisconnected(f"{self.url!r} failed: {exc}", reader=self.reader_id, url=self.url) from exc

    @abstractmethod
    def _scan(self, port: serial.SerialBase, timeout: float) -> TagRead | None:
        """Read one tag within ``timeout`` seconds; pyserial/OS errors propagate to :meth:`scan`."""

    def scan_tags(self, window_s: float, elapsed_s: float = 0.0) -> dict[str, float | None]:
        """UID → strongest RSS (``None`` when the reader reports none) of the tags read during ``window_s``.

        A terminal's reader: ``elapsed_s`` (the time since the previous window) matters to simulated
        readers only. A closed port is reopened first; a failing one ends the window early (logged and
        counted in :attr:`window_failures`), and the next window tries again.
        """
        seen: dict[str, float | None] = {}
        deadline = time.monotonic() + window_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                if not self.is_open:
                    self.reopen()
                read = self.scan(min(left, 0.1))
            except ReaderError as exc:
                self.window_failures += 1
                log.warning("reader %s (%s): %s", self.reader_id, self.url, exc)
                break
            if read is None or not read.uid:
                continue
            previous = seen.get(read.uid)
            if read.uid not in seen or (read.rss is not None and (previous is None or read.rss > previous)):
                seen[read.uid] = read.rss
        return seen

    # ---------------------------------------------------------------- for the drivers

    def _tag_read(self, uid: str, cell: CarpetCell | None = None) -> TagRead:
        """A read of ``uid``: ``cell`` from tag memory if given, else from the tag map."""
        uid = uid.upper()
        if cell is None:
            cell = self.tag_map.get(uid)
        if cell is not None and not cell.carpet and self.carpet:
            cell = CarpetCell(cell.m, cell.n, cell.x, cell.y, carpet=self.carpet)
        return TagRead(reader=self.reader_id, time=time.time(), cell=cell, uid=uid)

    def _count_reject(self, reject: Reject) -> None:
        if reject.kind == "checksum":
            self.stats.bad_checksum += 1
        elif reject.kind == "truncated":
            self.stats.truncated += 1
        else:
            self.stats.garbage_bytes += len(reject.data)
        self._log_bad(reject.kind, reject.reason, reject.data)

    def _count_error(self, error: FrameError) -> None:
        self.stats.malformed += 1
        self._log_bad(error.kind, str(error), error.data)

    def _log_bad(self, kind: str, reason: str, data: bytes) -> None:
        log.debug("reader %s: skipped %s frame (%s): %s", self.reader_id, kind, reason, data.hex(" "))
        now = time.monotonic()
        if now - self._last_warning >= WARN_EVERY_S:
            self._last_warning = now
            s = self.stats
            log.warning(
                "reader %s (%s): skipping bad input: %d bad checksum, %d truncated, %d malformed, %d garbage bytes",
                self.reader_id,
                self.url,
                s.bad_checksum,
                s.truncated,
                s.malformed,
                s.garbage_bytes,
            )


def read_some(port: serial.SerialBase, wait: float) -> bytes:
    """Whatever the port holds now, else wait up to ``wait`` seconds for at least one byte.

    The port keeps its :data:`READ_SLICE_S` timeout: changing a pyserial timeout reconfigures the tty
    on every call (and fails with EINVAL on some kernels' ptys opened with parity). Waits are whole
    slices of blocking reads, then a tail of 1 ms polls, so a scan never overruns its deadline.
    """
    waiting = port.in_waiting
    if waiting:
        return port.read(waiting)
    deadline = time.monotonic() + wait
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return b""
        if remaining >= READ_SLICE_S:
            first = port.read(1)
            if first:
                waiting = port.in_waiting
                return first + port.read(waiting) if waiting else first
        else:
            time.sleep(min(remaining, 0.001))
            waiting = port.in_waiting
            if waiting:
                return port.read(waiting)
