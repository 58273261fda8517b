"""Simulated reader devices that speak the real bytes of each protocol, for tests, demos and benchmarks.

A device runs a thread serving a :mod:`~roomsense.agents.runtime.devices.transport` (pty pair, TCP
socket or a pyserial port). What it reads is set by :meth:`SimDevice.show` / :meth:`SimDevice.hide`
or by a :class:`Script` of tags over time. Faults are injected one by one (:meth:`SimDevice.inject`)
or at random rates (:class:`FaultPlan`); :attr:`SimDevice.sent` counts what was actually put on the
wire, so a test can compare a driver's counters with the device's. ``stop()`` takes the device away
(drivers see :class:`~roomsense.agents.runtime.devices.ReaderDisconnected`), ``start()`` brings it
back at the same path or port.
"""

from __future__ import annotations

import random
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from roomsense.agents.runtime.devices.transport import Transport
from roomsense.protocol.frames import rdm6300 as rdm
from roomsense.protocol.frames.errors import FrameFormatError
from roomsense.protocol.frames.feig import BROADCAST_ADDRESS, FeigFrame, FeigFrameParser
from roomsense.protocol.frames.feig_iso import (
    ISO_INVENTORY,
    ISO_READ_MULTIPLE_BLOCKS,
    ISO_WRITE_MULTIPLE_BLOCKS,
    STATUS_ISO_ERROR,
    STATUS_NO_TRANSPONDER,
    STATUS_OK,
    InventoryRecord,
    decode_read_blocks_params,
    decode_request,
    decode_write_blocks_params,
    inventory_response,
    read_blocks_response,
    status_response,
)
from roomsense.protocol.frames.tagmemory import CELL_BLOCK, CELL_BLOCK_SIZE, encode_cell_block
from roomsense.protocol.messages import CarpetCell

Fault = Literal["checksum", "truncated", "garbage"]
FAULTS: tuple[Fault, ...] = ("checksum", "truncated", "garbage")
STATUS_UNKNOWN_COMMAND = 0x80
ISO_ERROR_UNKNOWN = 0x0F


@dataclass(frozen=True, slots=True)
class SimTag:
    """A tag in the field. ``uid``: 10 hex digits (EM4100) or 16 (ISO 15693); ``cell`` is what its memory holds."""

    uid: str
    cell: CarpetCell | None = None


@dataclass(slots=True)
class SentCounts:
    """What a device put on the wire (``frames_ok`` are good frames; garbage is counted in bytes)."""

    frames_ok: int = 0
    bad_checksum: int = 0
    truncated: int = 0
    garbage_bytes: int = 0
    requests: int = 0
    dropped: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass
class FaultPlan:
    """Random faults: ``rates`` maps a fault to its probability per frame (drawn in order, at most one)."""

    rates: Mapping[Fault, float] = field(default_factory=dict)
    seed: int = 0

    def __post_init__(self) -> None:
        for fault, rate in self.rates.items():
            if fault not in FAULTS or not 0.0 <= rate <= 1.0:
                raise ValueError(f"fault rate {fault}={rate}: faults are {', '.join(FAULTS)}, rates in 0..1")
        self.random = random.Random(self.seed)

    def draw(self) -> Fault | None:
        for fault in FAULTS:
            rate = self.rates.get(fault, 0.0)
            if rate and self.random.random() < rate:
                return fault
        return None


@dataclass(frozen=True)
class Script:
    """Tags present over time: ``steps`` of ``(seconds, tag or None)``, played from ``start()``; ``loop`` repeats."""

    steps: Sequence[tuple[float, SimTag | None]]
    loop: bool = False

    def tag_at(self, elapsed: float) -> SimTag | None:
        total = sum(duration for duration, _ in self.steps)
        if not self.steps or total <= 0:
            return None
        if self.loop:
            elapsed %= total
        for duration, tag in self.steps:
            if elapsed < duration:
                return tag
            elapsed -= duration
        return self.steps[-1][1]


class SimDevice(ABC):
    """Base of the simulated devices: thread, transport, present tag, faults and counters."""

    POLL_S = 0.005

    def __init__(
        self,
        transport: Transport,
        *,
        script: Script | None = None,
        faults: FaultPlan | None = None,
        seed: int = 0,
    ) -> None:
        self.transport = transport
        self.script = script
        self.faults = faults or FaultPlan()
        self.sent = SentCounts()
        self.random = random.Random(seed)
        self._tag: SimTag | None = None
        self._use_script = script is not None
        self._queued_faults: deque[Fault] = deque()
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started_at = 0.0
        self.error: BaseException | None = None

    # ---------------------------------------------------------------- control

    @property
    def url(self) -> str:
        return self.transport.url

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> SimDevice:
        if self._thread is not None:
            return self
        self.transport.open()
        self._stop.clear()
        self._started_at = time.monotonic()
        self._thread = threading.Thread(target=self._serve, name=f"{type(self).__name__}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join()
        self.transport.close()

    def restart(self) -> None:
        self.stop()
        self.start()

    def __enter__(self) -> SimDevice:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def show(self, tag: SimTag | None) -> None:
        """Put ``tag`` in the field (``None``: empty field); overrides the script from now on."""
        with self._changed:
            self._tag = tag
            self._use_script = False

    def hide(self) -> None:
        self.show(None)

    def inject(self, *faults: Fault) -> None:
        """Corrupt the next frames, one fault per frame, in this order."""
        for fault in faults:
            if fault not in FAULTS:
                raise ValueError(f"unknown fault {fault!r} (known: {', '.join(FAULTS)})")
        with self._changed:
            self._queued_faults.extend(faults)

    def wait_until(self, predicate: Callable[[SentCounts], bool], timeout: float = 5.0) -> bool:
        """Block until ``predicate(self.sent)`` holds and all of it is on the wire; a test's sync point, not a timer."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not (predicate(self.sent) and self.transport.pending_output == 0):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(min(remaining, 0.005))
        return True

    @property
    def tag(self) -> SimTag | None:
        if self._use_script and self.script is not None:
            return self.script.tag_at(time.monotonic() - self._started_at)
        return self._tag

    # ---------------------------------------------------------------- for subclasses

    def _next_fault(self) -> Fault | None:
        if self._queued_faults:
            return self._queued_faults.popleft()
        return self.faults.draw()

    def _emit(self, good: bytes, corrupt: Callable[[bytes, Fault], bytes | None]) -> None:
        """Send one frame, corrupted by the next fault if any, and count what went out."""
        with self._changed:
            fault = self._next_fault()
            data = good if fault is None else corrupt(good, fault)
            if data is None or not self.transport.send(data):
                self.sent.dropped += 1
            elif fault is None:
                self.sent.frames_ok += 1
            elif fault == "garbage":
                self.sent.garbage_bytes += len(data) - len(good)
                self.sent.frames_ok += 1
            elif fault == "checksum":
                self.sent.bad_checksum += 1
            else:
                self.sent.truncated += 1
            self._changed.notify_all()

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                self._step(self.transport.poll(self.POLL_S))
        except BaseException as exc:
            self.error = exc
            raise

    @abstractmethod
    def _step(self, received: bytes) -> None:
        """Handle one poll's input (maybe empty) and send what is due."""


class Rdm6300Device(SimDevice):
    """An RDM6300: every ``interval`` seconds, while a tag is present, one frame of ``variant``.

    ``show(tag, frames=N)`` sends exactly N frames of that tag, then the field is empty again.
    """

    def __init__(
        self, transport: Transport, *, interval: float = 0.01, variant: rdm.Variant = "ascii", **kw: Any
    ) -> None:
        super().__init__(transport, **kw)
        self.interval = interval
        self.variant = variant
        self._frames_left: int | None = None
        self._next_at = 0.0

    def show(self, tag: SimTag | None, frames: int | None = None) -> None:
        with self._changed:
            self._frames_left = frames
            super().show(tag)

    def _step(self, received: bytes) -> None:
        now = time.monotonic()
        if now < self._next_at:
            return
        self._next_at = now + self.interval
        with self._changed:
            tag = self.tag
            if tag is None:
                return
            if self._frames_left is not None:
                if self._frames_left <= 0:
                    self._tag = None
                    return
                self._frames_left -= 1
            self._emit(rdm.encode(tag.uid, self.variant), self._corrupt)

    def _corrupt(self, frame: bytes, fault: Fault) -> bytes:
        if fault == "checksum":
            data = bytes.fromhex(frame[1:11].decode("ascii"))
            return rdm.encode(data, self.variant, checksum_value=(rdm.checksum(data) + 1) & 0xFF)
        if fault == "truncated":
            return frame[: self.random.randint(1, 11)]
        return bytes(self.random.choice(_RDM_GARBAGE) for _ in range(self.random.randint(1, 8))) + frame


_RDM_GARBAGE = bytes(b for b in range(256) if b not in b"0123456789ABCDEFabcdef\x02\x03")
"""Line noise that can neither start nor continue a frame, so a device's counts are exact."""


class FeigDevice(SimDevice):
    """A FEIG ISO 15693 reader at bus address ``address`` answering Inventory and Read Multiple Blocks.

    Several tags may be in the field (``show_many``); the inventory lists them all. A tag's cell block
    holds its ``cell`` in the :mod:`~roomsense.protocol.frames.tagmemory` layout (zeros when ``None``).
    ``silent=True`` makes it hear requests without answering (a hung reader).
    """

    def __init__(self, transport: Transport, *, address: int = 0, **kw: Any) -> None:
        super().__init__(transport, **kw)
        self.address = address
        self.silent = False
        self.written: dict[str, dict[int, bytes]] = {}
        """Blocks written with Write Multiple Blocks, by UID (they override the tags' cells)."""
        self._many: tuple[SimTag, ...] = ()
        self._parser = FeigFrameParser(min_length=5)

    def show(self, tag: SimTag | None) -> None:
        with self._changed:
            self._many = ()
            super().show(tag)

    def show_many(self, tags: Iterable[SimTag]) -> None:
        """Put several tags in the field at once (the inventory lists them in this order)."""
        with self._changed:
            super().show(None)
            self._many = tuple(tags)

    def _field(self) -> tuple[SimTag, ...]:
        if self._many:
            return self._many
        tag = self.tag
        return () if tag is None else (tag,)

    def start(self) -> SimDevice:
        self._parser = FeigFrameParser(min_length=5)
        return super().start()

    def _step(self, received: bytes) -> None:
        if not received:
            return
        for item in self._parser.feed(received):
            if isinstance(item, FeigFrame):
                self._answer(item)

    def _answer(self, request: FeigFrame) -> None:
        if request.address not in (self.address, BROADCAST_ADDRESS):
            return
        with self._changed:
            self.sent.requests += 1
            self._changed.notify_all()
        if self.silent:
            return
        try:
            command, params = decode_request(request)
        except FrameFormatError:
            self._emit(status_response(self.address, STATUS_UNKNOWN_COMMAND), self._corrupt)
            return
        tags = self._field()
        if command == ISO_INVENTORY:
            records = [InventoryRecord(bytes.fromhex(tag.uid)) for tag in tags]
            self._emit(inventory_response(self.address, records), self._corrupt)
        elif command == ISO_READ_MULTIPLE_BLOCKS:
            self._emit(self._read_blocks(params, tags), self._corrupt)
        elif command == ISO_WRITE_MULTIPLE_BLOCKS:
            self._emit(self._write_blocks(params, tags), self._corrupt)
        else:
            self._emit(status_response(self.address, STATUS_UNKNOWN_COMMAND), self._corrupt)

    def _read_blocks(self, params: bytes, tags: tuple[SimTag, ...]) -> bytes:
        try:
            request = decode_read_blocks_params(params)
        except FrameFormatError:
            return status_response(self.address, STATUS_UNKNOWN_COMMAND)
        if request.uid is not None:
            tags = tuple(tag for tag in tags if bytes.fromhex(tag.uid) == request.uid)
        if not tags:
            return status_response(self.address, STATUS_NO_TRANSPONDER)
        cell = tags[0].cell
        memory = {CELL_BLOCK: encode_cell_block(cell) if cell else bytes(CELL_BLOCK_SIZE)}
        memory.update(self.written.get(tags[0].uid.upper(), {}))
        wanted = range(request.first_block, request.first_block + request.count)
        blocks = [memory.get(block, bytes(CELL_BLOCK_SIZE)) for block in wanted]
        return read_blocks_response(self.address, blocks)

    def _write_blocks(self, params: bytes, tags: tuple[SimTag, ...]) -> bytes:
        try:
            request = decode_write_blocks_params(params)
        except FrameFormatError:
            return status_response(self.address, STATUS_UNKNOWN_COMMAND)
        if request.uid is not None:
            tags = tuple(tag for tag in tags if bytes.fromhex(tag.uid) == request.uid)
        if not tags:
            return status_response(self.address, STATUS_NO_TRANSPONDER)
        if any(len(block) != CELL_BLOCK_SIZE for block in request.blocks):
            return status_response(self.address, STATUS_ISO_ERROR, bytes([ISO_ERROR_UNKNOWN, request.first_block]))
        memory = self.written.setdefault(tags[0].uid.upper(), {})
        for offset, block in enumerate(request.blocks):
            memory[request.first_block + offset] = block
        return status_response(self.address, STATUS_OK)

    def _corrupt(self, frame: bytes, fault: Fault) -> bytes:
        if fault == "checksum":
            return frame[:-1] + bytes([frame[-1] ^ 0xA5])
        if fault == "truncated":
            return frame[: max(3, len(frame) // 2)]
        count = self.random.randint(1, 8)
        first = self.random.choice([b for b in range(256) if b != count])
        return bytes([first] + [self.random.randrange(256) for _ in range(count - 1)]) + frame
