"""The master circuit's serial protocol: one address byte out, W payload bytes back.

The PC writes one byte, the tile address (1..255). The master answers with
exactly ``W`` bytes (``W = 13`` in the paper), laid out as::

    offset  0      1 ............ 10   11  12   13 .. W-1
            tile   10 ASCII hex ID     2 hex    0x00 padding
            echo   (RDM6300 data)      XOR sum

* **tag**: byte 0 echoes the address; bytes 1-10 are the RDM6300's ten ASCII
  hex digits (version byte + 32-bit card number); bytes 11-12 are its two
  ASCII hex digits of the XOR of the five ID bytes. This is the RDM6300's own
  14-byte frame (``0x02`` + 10 hex + 2 hex + ``0x03``) with STX/ETX dropped —
  the nRF24L01 packet already frames and CRC-checks the payload — and the tile
  number the slave sends "along with" the ID put in front. That is why W = 13.
* **no tag**: the echo byte, then ``W-1`` zero bytes (the paper's "zeros").
* **error**: the echo byte, ``0xFF`` (neither a hex digit nor zero), an error
  code byte (:class:`ErrorCode`), then zeros.

A reply whose echo is not the polled address, whose ID is not hex, whose
checksum does not match, or that fits none of the three shapes is *garbled*
(:class:`MasterFrameError`). ``W`` may be larger than 13 (more padding);
never smaller, since the ID needs 12 bytes.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from roomsense.protocol.errors import ProtocolError

MIN_W = 13
ERROR_MARKER = 0xFF
ID_HEX_DIGITS = 10
_HEX = frozenset(b"0123456789ABCDEFabcdef")


class ErrorCode(enum.IntEnum):
    """What the master reports instead of a reading."""

    NO_ACK = 0x01
    """The slave did not answer over the air (the paper's 11 % wireless errors)."""
    SLAVE_CHECKSUM = 0x02
    """The slave's reader sent a frame whose checksum did not match."""
    READER_FAULT = 0x03
    """The slave's reader did not respond."""
    UNKNOWN_TILE = 0x04
    """The master has no slave with this address."""
    # Codes from 0x80 are the PC's own verdicts on a poll; they never appear on the wire.
    TIMEOUT = 0x80
    """The master did not answer W bytes in time."""
    GARBLED = 0x81
    """The master's answer was not a valid frame."""
    DISCONNECTED = 0x82
    """The master's serial port is gone."""


WIRE_ERROR_CODES = frozenset(code for code in ErrorCode if code < 0x80)


class MasterFrameError(ProtocolError, ValueError):
    """A master reply that is not a valid frame; ``offset`` is the first bad byte (-1: the whole frame)."""

    def __init__(self, message: str, *, frame: bytes, offset: int = -1) -> None:
        self.frame = bytes(frame)
        self.offset = offset
        where = f" at byte {offset}" if offset >= 0 else ""
        super().__init__(f"garbled master frame{where}: {message} (frame {self.frame.hex(' ')})")


@dataclass(frozen=True, slots=True)
class TileReading:
    """One tile's answer: a tag, nothing, or an error code (exactly one of ``tag``/``error`` or neither)."""

    tile: int
    tag: str | None = None
    error: ErrorCode | None = None

    @property
    def is_error(self) -> bool:
        return self.error is not None

    @property
    def is_empty(self) -> bool:
        return self.tag is None and self.error is None


_WIRE_CODES = {int(code): code for code in WIRE_ERROR_CODES}


def check_w(w: int) -> int:
    if w < MIN_W:
        raise MasterFrameError(f"payload width W={w} is below the {MIN_W} bytes a tag ID needs", frame=b"")
    return w


def check_tile(tile: int) -> int:
    if not 1 <= tile <= 255:
        raise ValueError(f"tile address {tile} is outside 1..255 (one address byte)")
    return tile


def normalize_tag(tag: str) -> str:
    """A tag ID as 10 upper-case hex digits; raises ValueError naming the bad value."""
    text = tag.strip().upper()
    if len(text) != ID_HEX_DIGITS or any(ch not in "0123456789ABCDEF" for ch in text):
        raise ValueError(f"tag {tag!r} is not {ID_HEX_DIGITS} hex digits (an RDM6300 ID such as '0A00B1C2D3')")
    return text


def tag_checksum(tag: str) -> int:
    """The RDM6300 checksum: XOR of the five ID bytes."""
    checksum = 0
    for byte in bytes.fromhex(normalize_tag(tag)):
        checksum ^= byte
    return checksum


def rdm6300_frame(tag: str) -> bytes:
    """The reader's own 14-byte frame: STX, 10 hex digits, 2 hex checksum digits, ETX."""
    text = normalize_tag(tag)
    return b"\x02" + text.encode() + f"{tag_checksum(text):02X}".encode() + b"\x03"


def encode_request(tile: int) -> bytes:
    return bytes((check_tile(tile),))


def encode_reply(reading: TileReading, w: int = MIN_W) -> bytes:
    """The W bytes a master sends for ``reading``."""
    check_w(w)
    head = bytes((check_tile(reading.tile),))
    if reading.error is not None:
        if reading.error not in WIRE_ERROR_CODES:
            raise ValueError(f"error code {reading.error.name} is the PC's own and never sent by a master")
        body = bytes((ERROR_MARKER, int(reading.error)))
    elif reading.tag is not None:
        text = normalize_tag(reading.tag)
        body = text.encode() + f"{tag_checksum(text):02X}".encode()
    else:
        body = b""
    return (head + body).ljust(w, b"\x00")


def decode_reply(frame: bytes, *, tile: int, w: int = MIN_W) -> TileReading:
    """Decode the reply to a poll of ``tile``; raises :class:`MasterFrameError` when garbled."""
    check_w(w)
    if len(frame) != w:
        raise MasterFrameError(f"expected {w} bytes, got {len(frame)}", frame=frame)
    if frame[0] != tile:
        raise MasterFrameError(f"tile echo {frame[0]} does not match the polled tile {tile}", frame=frame, offset=0)
    body = frame[1:]
    if body[0] == ERROR_MARKER:
        code = _WIRE_CODES.get(body[1])
        if code is None:
            raise MasterFrameError(f"unknown error code 0x{body[1]:02x}", frame=frame, offset=2)
        _check_zeros(frame, 3)
        return TileReading(tile, error=code)
    if not any(body):
        return TileReading(tile)
    for offset in range(1, 1 + ID_HEX_DIGITS + 2):
        if frame[offset] not in _HEX:
            raise MasterFrameError(f"byte 0x{frame[offset]:02x} is not an ASCII hex digit", frame=frame, offset=offset)
    _check_zeros(frame, MIN_W)
    tag = frame[1 : 1 + ID_HEX_DIGITS].decode().upper()
    sent = int(frame[1 + ID_HEX_DIGITS : MIN_W], 16)
    computed = tag_checksum(tag)
    if sent != computed:
        raise MasterFrameError(
            f"checksum 0x{sent:02X} does not match the ID's 0x{computed:02X}", frame=frame, offset=1 + ID_HEX_DIGITS
        )
    return TileReading(tile, tag=tag)


def _check_zeros(frame: bytes, start: int) -> None:
    for offset in range(start, len(frame)):
        if frame[offset]:
            raise MasterFrameError(f"padding byte is 0x{frame[offset]:02x}, not 0x00", frame=frame, offset=offset)
