"""FEIG OBID standard protocol frame (ISO 15693 desktop and mid-range readers, e.g. ID ISC.MR101, ID CPR30).

Host → reader and reader → host frames have the same shape (all fields one byte unless noted)::

    request    LENGTH  COM-ADR  COMMAND  DATA …                 CRC16 (2 bytes, LSB first)
    response   LENGTH  COM-ADR  COMMAND  STATUS  DATA …         CRC16 (2 bytes, LSB first)

``LENGTH`` counts every byte of the frame, itself and the CRC included (5…255). ``COM-ADR`` is the
reader's bus address 0…254; every reader also answers address 255. The CRC is FEIG's "CCITT-CRC16,
polynomial 0x8408, start value 0xFFFF, direction backward" over bytes 1…n-2, i.e. CRC-16/MCRF4XX
(reflected 0x1021, init 0xFFFF, no final XOR; check value 0x6F91 for ``b"123456789"``), sent low byte
first. Multi-byte values inside DATA are sent MSB first. Frames longer than 255 bytes (FEIG's advanced
frame, starting with STX 0x02 and a 2-byte length) are not used here.

The protocol has no start delimiter: :class:`FeigFrameParser` finds frames by a plausible ``LENGTH``
followed by a matching CRC (optionally also the expected address and command) and reports the bytes it
skips.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import FrameFormatError
from .reject import ParserCounts, Reject

MIN_FRAME_LEN = 5
MAX_FRAME_LEN = 255
BROADCAST_ADDRESS = 255
BAUD = 38400


def crc16_mcrf4xx(data: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """FEIG's CRC16: polynomial 0x8408 (reflected), preset 0xFFFF, no final XOR."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


@dataclass(frozen=True, slots=True)
class FeigFrame:
    """One frame with a good CRC. ``payload`` is everything between COMMAND and the CRC."""

    address: int
    command: int
    payload: bytes

    @property
    def status(self) -> int:
        """A response's STATUS byte."""
        if not self.payload:
            raise FrameFormatError(f"frame of command 0x{self.command:02X} has no STATUS byte")
        return self.payload[0]

    @property
    def data(self) -> bytes:
        """A response's DATA (after STATUS)."""
        return self.payload[1:]

    def encode(self) -> bytes:
        return encode_frame(self.address, self.command, self.payload)


def encode_frame(address: int, command: int, payload: bytes = b"") -> bytes:
    """``LENGTH COM-ADR COMMAND payload CRC16``."""
    length = 3 + len(payload) + 2
    if length > MAX_FRAME_LEN:
        raise FrameFormatError(f"payload of {len(payload)} bytes does not fit a standard frame (max 250)")
    for value, what in ((address, "COM-ADR"), (command, "COMMAND")):
        if not 0 <= value <= 0xFF:
            raise FrameFormatError(f"{what} {value} is not a byte")
    body = bytes([length, address, command]) + payload
    return body + crc16_mcrf4xx(body).to_bytes(2, "little")


def decode_frame(raw: bytes) -> FeigFrame:
    """Decode exactly one frame; raises :class:`FrameFormatError` naming what is wrong."""
    if len(raw) < MIN_FRAME_LEN:
        raise FrameFormatError(f"a FEIG frame has at least {MIN_FRAME_LEN} bytes, got {len(raw)}")
    if raw[0] != len(raw):
        raise FrameFormatError(f"LENGTH byte says {raw[0]}, frame has {len(raw)} bytes")
    expected = crc16_mcrf4xx(raw[:-2])
    got = int.from_bytes(raw[-2:], "little")
    if got != expected:
        raise FrameFormatError(f"CRC16 0x{got:04X}, expected 0x{expected:04X}")
    return FeigFrame(raw[1], raw[2], bytes(raw[3:-2]))


def _crc_ok(candidate: bytes | bytearray) -> bool:
    return crc16_mcrf4xx(candidate[:-2]) == int.from_bytes(candidate[-2:], "little")


@dataclass(slots=True)
class FeigFrameParser:
    """Incremental parser. ``address``/``command``, when set, are required of every frame it accepts.

    ``min_length`` is 5 for requests, 6 for responses (they carry STATUS).
    """

    address: int | None = None
    command: int | None = None
    min_length: int = MIN_FRAME_LEN
    counts: ParserCounts = field(default_factory=ParserCounts)
    _buffer: bytearray = field(default_factory=bytearray)

    @property
    def pending(self) -> bytes:
        return bytes(self._buffer)

    def reset(self) -> None:
        self._buffer.clear()

    def feed(self, chunk: bytes) -> list[FeigFrame | Reject]:
        out: list[FeigFrame | Reject] = []
        buf = self._buffer
        buf.extend(chunk)
        while buf:
            found = self._find(buf)
            if found is None:
                break
            offset, length = found
            if offset:
                out.append(self._skipped(bytes(buf[:offset]), followed=True))
            raw = bytes(buf[offset : offset + length])
            del buf[: offset + length]
            self.counts.frames += 1
            out.append(FeigFrame(raw[1], raw[2], raw[3:-2]))
        excess = len(buf) - 2 * MAX_FRAME_LEN
        if excess > 0:
            out.append(self._skipped(bytes(buf[:excess]), followed=True))
            del buf[:excess]
        return out

    def flush(self) -> list[Reject]:
        """Give up on what is pending (the line went quiet) and report it."""
        if not self._buffer:
            return []
        reject = self._skipped(bytes(self._buffer))
        self._buffer.clear()
        return [reject]

    def _find(self, buf: bytearray) -> tuple[int, int] | None:
        for offset in range(len(buf)):
            length = buf[offset]
            if length < self.min_length or offset + length > len(buf):
                continue
            if self.address is not None and buf[offset + 1] not in (self.address, BROADCAST_ADDRESS):
                continue
            if self.command is not None and buf[offset + 2] != self.command:
                continue
            if _crc_ok(buf[offset : offset + length]):
                return offset, length
        return None

    def _skipped(self, data: bytes, *, followed: bool = False) -> Reject:
        """Classify skipped bytes by their first byte read as a LENGTH.

        Before a good frame (``followed``) only an exactly complete frame counts as a bad checksum, the
        rest is garbage; when the line went quiet a complete frame is a bad checksum and a shorter one
        (3 bytes or more) a truncated frame.
        """
        length = data[0]
        plausible = length >= self.min_length
        if plausible and (length == len(data) if followed else length <= len(data)):
            self.counts.bad_checksum += 1
            return Reject("checksum", data, "no frame with a matching CRC16 starts here")
        if plausible and not followed and len(data) >= 3:
            self.counts.truncated += 1
            return Reject("truncated", data, f"LENGTH {length} but only {len(data)} bytes came")
        self.counts.garbage_bytes += len(data)
        return Reject("garbage", data, "bytes outside a frame")
