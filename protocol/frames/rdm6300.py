"""RDM6300 / EM4100 125 kHz reader frames.

The reader sends, at 9600 baud 8N1, one frame per decoded tag and repeats it while the tag stays in
the field. Two variants exist:

==========  ======  ==================================================================
variant     bytes   layout
==========  ======  ==================================================================
``ascii``   14      ``02`` · 10 ASCII hex (2 version + 8 tag) · 2 ASCII hex checksum · ``03``
``binary``  13      ``02`` · 10 ASCII hex (2 version + 8 tag) · 1 checksum byte · ``03``
==========  ======  ==================================================================

The checksum is the XOR of the five bytes the ten hex digits encode. The ``binary`` variant is sent by
common RDM6300 clones. The two are told apart by byte 12: ``03`` ends a binary frame, while in an ascii
frame byte 12 is a hex digit. Example (tag ``0x62E3086C``, version ``0x1A``)::

    02 31 41 36 32 45 33 30 38 36 43 46 46 03     "1A62E3086C" + "FF" (0x1A^0x62^0xE3^0x08^0x6C = 0xFF)

:class:`Rdm6300Parser` takes arbitrary chunks and returns whole frames and :class:`~.reject.Reject`
records; it resynchronizes on the next ``02`` after any bad byte.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .errors import FrameFormatError
from .reject import ParserCounts, Reject

STX = 0x02
ETX = 0x03
ASCII_FRAME_LEN = 14
BINARY_FRAME_LEN = 13
BAUD = 9600

Variant = Literal["ascii", "binary"]

_HEX = frozenset(b"0123456789ABCDEFabcdef")


@dataclass(frozen=True, slots=True)
class Rdm6300Frame:
    """One good frame: the 5 data bytes (version byte then the 32-bit tag number) and the bytes it came in."""

    data: bytes
    variant: Variant = "ascii"
    raw: bytes = b""

    @property
    def version(self) -> int:
        return self.data[0]

    @property
    def tag(self) -> int:
        return int.from_bytes(self.data[1:], "big")

    @property
    def uid(self) -> str:
        """The ten hex digits as printed on EM4100 cards' data sheets: version then tag, upper case."""
        return self.data.hex().upper()


def checksum(data: bytes) -> int:
    """XOR of the data bytes."""
    value = 0
    for byte in data:
        value ^= byte
    return value


def encode(uid: str | bytes, variant: Variant = "ascii", *, checksum_value: int | None = None) -> bytes:
    """The frame a reader sends for a tag (``uid``: 10 hex digits or 5 bytes).

    ``checksum_value`` overrides the computed checksum (to build corrupted frames on purpose).
    """
    data = _uid_bytes(uid)
    value = checksum(data) if checksum_value is None else checksum_value
    if not 0 <= value <= 0xFF:
        raise FrameFormatError(f"checksum {value} is not a byte")
    digits = data.hex().upper().encode("ascii")
    if variant == "ascii":
        return bytes([STX]) + digits + f"{value:02X}".encode("ascii") + bytes([ETX])
    if variant == "binary":
        return bytes([STX]) + digits + bytes([value, ETX])
    raise FrameFormatError(f"unknown RDM6300 variant {variant!r} (known: ascii, binary)")


def _uid_bytes(uid: str | bytes) -> bytes:
    if isinstance(uid, bytes):
        if len(uid) != 5:
            raise FrameFormatError(f"an EM4100 id is 5 bytes, got {len(uid)}")
        return uid
    try:
        data = bytes.fromhex(uid)
    except ValueError:
        raise FrameFormatError(f"EM4100 id {uid!r} is not hex") from None
    if len(data) != 5:
        raise FrameFormatError(f"EM4100 id {uid!r} must be 10 hex digits, got {len(uid)}")
    return data


@dataclass(slots=True)
class Rdm6300Parser:
    """Incremental parser: ``feed`` any chunk, get the frames and rejects it completes.

    The buffer never holds more than one frame's bytes, so memory stays bounded whatever comes in.
    """

    counts: ParserCounts = field(default_factory=ParserCounts)
    _buffer: bytearray = field(default_factory=bytearray)

    @property
    def pending(self) -> bytes:
        """Bytes of a frame begun but not finished yet."""
        return bytes(self._buffer)

    def reset(self) -> None:
        self._buffer.clear()

    def flush(self) -> list[Reject]:
        """Give up on a pending partial frame (the line went quiet): report it as truncated."""
        if not self._buffer:
            return []
        reject = Reject("truncated", bytes(self._buffer), "frame not finished")
        self.counts.truncated += 1
        self._buffer.clear()
        return [reject]

    def feed(self, chunk: bytes) -> list[Rdm6300Frame | Reject]:
        out: list[Rdm6300Frame | Reject] = []
        buf = self._buffer
        buf.extend(chunk)
        while buf:
            if buf[0] != STX:
                start = buf.find(STX)
                junk = bytes(buf) if start < 0 else bytes(buf[:start])
                del buf[: len(junk)]
                self.counts.garbage_bytes += len(junk)
                out.append(Reject("garbage", junk, "bytes outside a frame"))
                continue
            result = self._try_frame(buf)
            if result is None:
                break
            out.append(result)
        return out

    def _try_frame(self, buf: bytearray) -> Rdm6300Frame | Reject | None:
        """Decode the frame at the head of ``buf`` (which starts with STX); ``None`` = need more bytes."""
        for i in range(1, min(len(buf), 11)):
            if buf[i] not in _HEX:
                return self._truncate(buf, i)
        if len(buf) < BINARY_FRAME_LEN:
            return None
        if buf[12] == ETX:
            data = bytes.fromhex(buf[1:11].decode("ascii"))
            frame_bytes = bytes(buf[:BINARY_FRAME_LEN])
            del buf[:BINARY_FRAME_LEN]
            return self._checked(frame_bytes, data, buf_value=frame_bytes[11], variant="binary")
        for i in (11, 12):
            if buf[i] not in _HEX:
                return self._truncate(buf, i)
        if len(buf) < ASCII_FRAME_LEN:
            return None
        if buf[13] != ETX:
            return self._truncate(buf, 13)
        frame_bytes = bytes(buf[:ASCII_FRAME_LEN])
        del buf[:ASCII_FRAME_LEN]
        data = bytes.fromhex(frame_bytes[1:11].decode("ascii"))
        return self._checked(frame_bytes, data, buf_value=int(frame_bytes[11:13], 16), variant="ascii")

    def _truncate(self, buf: bytearray, at: int) -> Reject:
        """The frame at the head ended early at byte ``at``: drop it and resync on what follows."""
        cut = bytes(buf[:at])
        del buf[:at]
        self.counts.truncated += 1
        return Reject("truncated", cut, f"unexpected byte 0x{buf[0]:02X} at offset {at}")

    def _checked(self, frame_bytes: bytes, data: bytes, *, buf_value: int, variant: Variant) -> Rdm6300Frame | Reject:
        expected = checksum(data)
        if buf_value != expected:
            self.counts.bad_checksum += 1
            return Reject("checksum", frame_bytes, f"checksum 0x{buf_value:02X}, expected 0x{expected:02X}")
        self.counts.frames += 1
        return Rdm6300Frame(data, variant, frame_bytes)
