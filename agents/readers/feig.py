"""FEIG ISO 15693 readers over the standard protocol frame (38400 baud 8E1 by default, polled).

One scan is an Inventory; when a tag answers, a Read Multiple Blocks of the cell block gives its
(m, n, x, y) (frames in :mod:`roomsense.protocol.frames.feig_iso`, memory layout in
:mod:`roomsense.protocol.frames.tagmemory`). Carpet tags never change, so a UID's cell is read once
and cached (``cache=false`` reads it every time). A blank tag falls back to the deployment's tag map.
:meth:`FeigReader.write_cell` programs a tag (Write Multiple Blocks) when a carpet is laid.

Before each request the input buffer is flushed, so a late answer to an earlier request is never
taken for the current one. A response that is cut short (no byte for ``gap_ms``) or has a bad CRC is
counted and the request is sent again, up to ``retries`` times within the scan's timeout. A frame
equal to the request just sent is the line's echo (RS-485 adapters, ``loop://``): counted and skipped.

FEIG readers ship at 38400 baud 8E1 (``parity=E``, the default). Some Linux kernels refuse termios
changes on a pty once even parity is set, so a simulated reader on a pty is opened with ``parity=N``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, ClassVar

import serial

from roomsense.agents.runtime.devices.errors import FrameError, ReaderCommandError, ReaderSpecError, ReaderTimeout
from roomsense.agents.runtime.devices.reader import ReaderDriver, read_some
from roomsense.protocol.frames.errors import FrameFormatError
from roomsense.protocol.frames.feig import BAUD, BROADCAST_ADDRESS, FeigFrame, FeigFrameParser
from roomsense.protocol.frames.feig_iso import (
    CMD_ISO_HOST,
    UID_LEN,
    check_write_response,
    decode_inventory,
    decode_read_blocks,
    inventory_request,
    read_blocks_request,
    write_blocks_request,
)
from roomsense.protocol.frames.tagmemory import CELL_BLOCK, decode_cell_block, encode_cell_block
from roomsense.protocol.messages import CarpetCell, TagRead

_PARITIES = {"E": serial.PARITY_EVEN, "N": serial.PARITY_NONE, "O": serial.PARITY_ODD}


class FeigReader(ReaderDriver):
    driver_name = "feig"
    default_baud = BAUD
    option_types: ClassVar[Mapping[str, type]] = {
        "address": int,
        "block": int,
        "cache": bool,
        "retries": int,
        "gap_ms": float,
        "parity": str,
    }

    def __init__(
        self,
        url: str,
        *,
        address: int = BROADCAST_ADDRESS,
        block: int = CELL_BLOCK,
        cache: bool = True,
        retries: int = 2,
        gap_ms: float = 30.0,
        parity: str = "E",
        **kwargs: Any,
    ) -> None:
        reader = kwargs.get("reader_id", "")
        if not 0 <= address <= 255:
            raise ReaderSpecError(f"address {address} is not 0..255", reader=reader)
        if not 0 <= block <= 255:
            raise ReaderSpecError(f"block {block} is not 0..255", reader=reader)
        if retries < 0 or gap_ms <= 0:
            raise ReaderSpecError(f"retries ({retries}) must be >= 0 and gap_ms ({gap_ms}) > 0", reader=reader)
        if parity.upper() not in _PARITIES:
            raise ReaderSpecError(f"parity {parity!r} is not one of E, N, O", reader=reader)
        self.address = address
        self.block = block
        self.cache = cache
        self.retries = retries
        self.gap = gap_ms / 1000.0
        self.serial_settings = {**type(self).serial_settings, "parity": _PARITIES[parity.upper()]}
        self._cells: dict[str, CarpetCell | None] = {}
        super().__init__(url, **kwargs)

    def _on_open(self, port: serial.SerialBase) -> None:
        super()._on_open(port)
        expected = None if self.address == BROADCAST_ADDRESS else self.address
        self._parser = FeigFrameParser(address=expected, command=CMD_ISO_HOST, min_length=6)

    def _scan(self, port: serial.SerialBase, timeout: float) -> TagRead | None:
        deadline = time.monotonic() + timeout
        frame = self._transact(port, inventory_request(self.address), deadline)
        if frame is None:
            return None
        try:
            records = decode_inventory(frame)
        except FrameFormatError as exc:
            self._count_error(FrameError(str(exc), kind="inventory", data=frame.encode(), reader=self.reader_id))
            return None
        if not records:
            return None
        record = records[0]
        uid = record.uid_hex
        if self.cache and uid in self._cells:
            return self._tag_read(uid, self._cells[uid])
        try:
            frame = self._transact(port, read_blocks_request(self.address, record.uid, self.block, 1), deadline)
        except ReaderTimeout:
            return self._tag_read(uid)
        if frame is None:
            return self._tag_read(uid)
        try:
            blocks = decode_read_blocks(frame)
            cell = decode_cell_block(blocks[0], self.carpet) if blocks else None
        except FrameFormatError as exc:
            self._count_error(FrameError(str(exc), kind="read-blocks", data=frame.encode(), reader=self.reader_id))
            return self._tag_read(uid)
        if self.cache:
            self._cells[uid] = cell
        return self._tag_read(uid, cell)

    def write_cell(self, uid: str, cell: CarpetCell, timeout: float = 1.0) -> None:
        """Program a carpet tag: write ``cell`` into the cell block of the tag ``uid`` (16 hex digits).

        Raises :class:`ReaderCommandError` when the tag is not in the field or refuses the write,
        :class:`ReaderTimeout` / :class:`ReaderDisconnected` as :meth:`scan` does.
        """
        try:
            uid_bytes = bytes.fromhex(uid)
            block = encode_cell_block(cell)
        except (ValueError, FrameFormatError) as exc:
            raise ReaderCommandError(f"cannot write {cell} to tag {uid!r}: {exc}", reader=self.reader_id) from None
        if len(uid_bytes) != UID_LEN:
            raise ReaderCommandError(f"tag UID {uid!r} is not {UID_LEN} bytes", reader=self.reader_id)
        request = write_blocks_request(self.address, uid_bytes, self.block, [block])
        with self._using_port() as port:
            frame = self._transact(port, request, time.monotonic() + timeout)
            self._cells.pop(uid.upper(), None)
        if frame is None:
            raise ReaderCommandError(f"no valid answer to the write to tag {uid}", reader=self.reader_id)
        try:
            check_write_response(frame)
        except FrameFormatError as exc:
            raise ReaderCommandError(f"writing tag {uid}: {exc}", reader=self.reader_id) from None

    def _transact(self, port: serial.SerialBase, request: bytes, deadline: float) -> FeigFrame | None:
        """Send ``request`` and return its response; ``None`` when only bad frames came back.

        Raises :class:`ReaderTimeout` when the reader sent nothing at all before ``deadline``.
        """
        heard = False
        attempts = 0
        while True:
            port.reset_input_buffer()
            self._parser.reset()
            port.write(request)
            attempts += 1
            retry = False
            while not retry:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                chunk = read_some(port, min(remaining, self.gap) if self._parser.pending else remaining)
                if not chunk:
                    if self._parser.pending:
                        for reject in self._parser.flush():
                            self._count_reject(reject)
                        heard = retry = True
                    continue
                for item in self._parser.feed(chunk):
                    if not isinstance(item, FeigFrame):
                        self._count_reject(item)
                        heard = retry = True
                    elif item.encode() == request:
                        self.stats.echoes += 1
                    else:
                        self.stats.frames_ok += 1
                        return item
                if retry and self._parser.pending:
                    retry = False
            if time.monotonic() >= deadline or attempts > self.retries:
                break
        for reject in self._parser.flush():
            self._count_reject(reject)
            heard = True
        if heard:
            return None
        self.stats.timeouts += 1
        raise ReaderTimeout(f"no answer from {self.url!r} within the scan timeout", reader=self.reader_id, url=self.url)
