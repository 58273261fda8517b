"""FEIG ``[0xB0]`` ISO host commands used to read a carpet tag: Inventory and Read Multiple Blocks.

Followed: FEIG's system manual of the ID ISC.MR/PR101 family (H60301-3e) and the ID CPR30 manual
(H01114-0e), which agree on these frames. Bytes are numbered from 1 as in FEIG's tables; ``CRC`` is
the 2-byte CRC16 of :mod:`.feig`, LSB first.

Inventory (``[0x01]``, MODE ``0x00`` = new inventory)::

    host → reader   07 ADR B0 01 00 CRC CRC
    reader → host   LEN ADR B0 00 DATA-SETS {TR-TYPE DSFID UID(8 bytes, MSB first)} × DATA-SETS CRC CRC
                    06 ADR B0 01 CRC CRC                       (STATUS 0x01: no transponder)

Read Multiple Blocks (``[0x23]``, MODE ``0x01`` = addressed, one block of 4 bytes from block 0)::

    host → reader   11 ADR B0 23 01 UID(8) DB-ADR DB-N CRC CRC
    reader → host   LEN ADR B0 00 DB-N DB-SIZE {SEC-STATUS DB(DB-SIZE bytes)} × DB-N CRC CRC
                    07 ADR B0 95 ISO-ERROR CRC CRC             (STATUS 0x95: the tag answered an error)

Example, an ISO 15693 tag with UID ``E0 07 00 00 12 34 56 78`` on carpet cell (m, n, x, y) =
(2, 1, 2, 11), reader address 255 (:func:`example_exchange` builds these frames)::

    → 07 FF B0 01 00 1C 56
    ← 11 FF B0 00 01 03 00 E0 07 00 00 12 34 56 78 A0 B0
    → 11 FF B0 23 01 E0 07 00 00 12 34 56 78 00 01 7E 1C
    ← 0D FF B0 00 01 04 00 02 01 02 0B 39 CA

The first request is byte for byte what existing FEIG HF host programs send for an inventory.

Write Multiple Blocks (``[0x24]``, MODE ``0x01``), used to program carpet tags::

    host → reader   LEN ADR B0 24 01 UID(8) DB-ADR DB-N DB-SIZE DB(DB-SIZE bytes) × DB-N CRC CRC
    reader → host   06 ADR B0 00 CRC CRC                       (written)
                    LEN ADR B0 03 DB-ADR-E CRC CRC             (STATUS 0x03: block address error)
                    LEN ADR B0 95 ISO-ERROR DB-ADR-E CRC CRC   (the tag refused)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from roomsense.protocol.messages import CarpetCell

from .errors import FrameFormatError
from .feig import FeigFrame, encode_frame
from .tagmemory import encode_cell_block

CMD_ISO_HOST = 0xB0
ISO_INVENTORY = 0x01
ISO_READ_MULTIPLE_BLOCKS = 0x23
ISO_WRITE_MULTIPLE_BLOCKS = 0x24

MODE_NEW_INVENTORY = 0x00
MODE_NON_ADDRESSED = 0x00
MODE_ADDRESSED = 0x01

STATUS_OK = 0x00
STATUS_NO_TRANSPONDER = 0x01
STATUS_ADDRESS_ERROR = 0x03
STATUS_MORE_DATA = 0x94
STATUS_ISO_ERROR = 0x95
DATA_STATUSES = frozenset({STATUS_OK, 0x83, STATUS_MORE_DATA, STATUS_ISO_ERROR})
"""Statuses after which FEIG sends response data."""

TR_TYPE_ISO15693 = 0x03
UID_LEN = 8


@dataclass(frozen=True, slots=True)
class InventoryRecord:
    """One transponder an inventory found."""

    uid: bytes
    tr_type: int = TR_TYPE_ISO15693
    dsfid: int = 0

    @property
    def uid_hex(self) -> str:
        return self.uid.hex().upper()


@dataclass(frozen=True, slots=True)
class ReadBlocksRequest:
    mode: int
    uid: bytes | None
    first_block: int
    count: int


@dataclass(frozen=True, slots=True)
class WriteBlocksRequest:
    mode: int
    uid: bytes | None
    first_block: int
    blocks: tuple[bytes, ...]


# ---------------------------------------------------------------- host side


def inventory_request(address: int) -> bytes:
    return encode_frame(address, CMD_ISO_HOST, bytes([ISO_INVENTORY, MODE_NEW_INVENTORY]))


def read_blocks_request(address: int, uid: bytes | None, first_block: int = 0, count: int = 1) -> bytes:
    """Read ``count`` blocks from ``first_block``: addressed to ``uid``, or non-addressed when ``None``."""
    if not (0 <= first_block <= 0xFF and 1 <= count <= 0xFF):
        raise FrameFormatError(f"block range {first_block}+{count} does not fit DB-ADR/DB-N bytes")
    if uid is None:
        payload = bytes([ISO_READ_MULTIPLE_BLOCKS, MODE_NON_ADDRESSED, first_block, count])
    else:
        payload = bytes([ISO_READ_MULTIPLE_BLOCKS, MODE_ADDRESSED]) + _uid(uid) + bytes([first_block, count])
    return encode_frame(address, CMD_ISO_HOST, payload)


def write_blocks_request(address: int, uid: bytes | None, first_block: int, blocks: Sequence[bytes]) -> bytes:
    """Write ``blocks`` (all of one size) from ``first_block``: addressed to ``uid``, or non-addressed."""
    if not blocks or not 0 <= first_block <= 0xFF or first_block + len(blocks) > 0x100:
        raise FrameFormatError(f"block range {first_block}+{len(blocks)} does not fit DB-ADR/DB-N bytes")
    size = len(blocks[0])
    if not 1 <= size <= 0xFF or any(len(block) != size for block in blocks):
        raise FrameFormatError("blocks to write must all have one size of 1..255 bytes")
    head = bytes([ISO_WRITE_MULTIPLE_BLOCKS, MODE_NON_ADDRESSED if uid is None else MODE_ADDRESSED])
    payload = head + (b"" if uid is None else _uid(uid)) + bytes([first_block, len(blocks), size]) + b"".join(blocks)
    return encode_frame(address, CMD_ISO_HOST, payload)


def check_write_response(frame: FeigFrame) -> None:
    """Raise :class:`FrameFormatError` unless a Write Multiple Blocks response says the blocks were written."""
    _check_command(frame)
    if frame.status == STATUS_OK:
        return
    if frame.status == STATUS_ISO_ERROR:
        code = frame.data[0] if frame.data else -1
        raise FrameFormatError(f"transponder refused the write: ISO 15693 error 0x{code:02X}")
    if frame.status == STATUS_ADDRESS_ERROR:
        raise FrameFormatError(f"block address error at block {frame.data[0] if frame.data else '?'}")
    raise FrameFormatError(f"write multiple blocks failed with STATUS 0x{frame.status:02X}")


def decode_inventory(frame: FeigFrame) -> list[InventoryRecord]:
    """The transponders of an inventory response (empty for STATUS 0x01)."""
    _check_command(frame)
    if frame.status == STATUS_NO_TRANSPONDER:
        if frame.data:
            raise FrameFormatError("inventory response with STATUS 0x01 (no transponder) carries data")
        return []
    if frame.status not in (STATUS_OK, STATUS_MORE_DATA):
        raise FrameFormatError(f"inventory failed with STATUS 0x{frame.status:02X}")
    data = frame.data
    if not data:
        raise FrameFormatError("inventory response has no DATA-SETS byte")
    count, records = data[0], data[1:]
    record_len = 2 + UID_LEN
    if len(records) != count * record_len:
        raise FrameFormatError(f"DATA-SETS {count} needs {count * record_len} bytes, got {len(records)}")
    return [
        InventoryRecord(
            uid=bytes(records[i + 2 : i + record_len]),
            tr_type=records[i],
            dsfid=records[i + 1],
        )
        for i in range(0, len(records), record_len)
    ]


def decode_read_blocks(frame: FeigFrame) -> list[bytes]:
    """The data blocks of a Read Multiple Blocks response, security status bytes dropped."""
    _check_command(frame)
    if frame.status == STATUS_ISO_ERROR:
        code = frame.data[0] if frame.data else -1
        raise FrameFormatError(f"transponder answered ISO 15693 error 0x{code:02X}")
    if frame.status != STATUS_OK:
        raise FrameFormatError(f"read multiple blocks failed with STATUS 0x{frame.status:02X}")
    data = frame.data
    if len(data) < 2:
        raise FrameFormatError("read multiple blocks response lacks DB-N and DB-SIZE")
    count, size = data[0], data[1]
    body = data[2:]
    if size == 0 or len(body) != count * (size + 1):
        raise FrameFormatError(f"DB-N {count} × (1 + DB-SIZE {size}) bytes expected, got {len(body)}")
    step = size + 1
    return [bytes(body[i + 1 : i + step]) for i in range(0, len(body), step)]


# ---------------------------------------------------------------- reader side (simulated devices)


def decode_request(frame: FeigFrame) -> tuple[int, bytes]:
    """``(ISO command, its parameters)`` of a ``[0xB0]`` request."""
    _check_command(frame)
    if not frame.payload:
        raise FrameFormatError("ISO host request without an ISO command byte")
    return frame.payload[0], frame.payload[1:]


def decode_read_blocks_params(params: bytes) -> ReadBlocksRequest:
    if not params:
        raise FrameFormatError("read multiple blocks request without MODE")
    mode = params[0]
    addressed = mode & 0x07 == MODE_ADDRESSED
    expected = 1 + (UID_LEN if addressed else 0) + 2
    if len(params) != expected:
        raise FrameFormatError(f"read multiple blocks request with MODE 0x{mode:02X} needs {expected} bytes")
    uid = params[1 : 1 + UID_LEN] if addressed else None
    return ReadBlocksRequest(mode, uid, params[-2], params[-1])


def decode_write_blocks_params(params: bytes) -> WriteBlocksRequest:
    if not params:
        raise FrameFormatError("write multiple blocks request without MODE")
    mode = params[0]
    addressed = mode & 0x07 == MODE_ADDRESSED
    head = 1 + (UID_LEN if addressed else 0)
    if len(params) < head + 3:
        raise FrameFormatError("write multiple blocks request lacks DB-ADR, DB-N or DB-SIZE")
    first, count, size = params[head], params[head + 1], params[head + 2]
    data = params[head + 3 :]
    if size == 0 or len(data) != count * size:
        raise FrameFormatError(f"DB-N {count} × DB-SIZE {size} bytes expected, got {len(data)}")
    uid = params[1:head] if addressed else None
    return WriteBlocksRequest(mode, uid, first, tuple(data[i : i + size] for i in range(0, len(data), size)))


def inventory_response(address: int, records: Sequence[InventoryRecord]) -> bytes:
    if not records:
        return encode_frame(address, CMD_ISO_HOST, bytes([STATUS_NO_TRANSPONDER]))
    body = bytearray([STATUS_OK, len(records)])
    for record in records:
        body += bytes([record.tr_type, record.dsfid]) + _uid(record.uid)
    return encode_frame(address, CMD_ISO_HOST, bytes(body))


def read_blocks_response(address: int, blocks: Sequence[bytes]) -> bytes:
    if not blocks:
        raise FrameFormatError("a read multiple blocks response needs at least one block")
    size = len(blocks[0])
    if any(len(block) != size for block in blocks):
        raise FrameFormatError("all blocks of one response have the same size")
    body = bytearray([STATUS_OK, len(blocks), size])
    for block in blocks:
        body += b"\x00" + block
    return encode_frame(address, CMD_ISO_HOST, bytes(body))


def status_response(address: int, status: int, data: bytes = b"") -> bytes:
    return encode_frame(address, CMD_ISO_HOST, bytes([status]) + data)


def example_exchange(address: int = 0xFF) -> list[bytes]:
    """The four frames of the module docstring's example."""
    uid = bytes.fromhex("E007000012345678")
    return [
        inventory_request(address),
        inventory_response(address, [InventoryRecord(uid)]),
        read_blocks_request(address, uid, 0, 1),
        read_blocks_response(address, [encode_cell_block(CarpetCell(2, 1, 2, 11))]),
    ]


def _uid(uid: bytes) -> bytes:
    if len(uid) != UID_LEN:
        raise FrameFormatError(f"an ISO 15693 UID is {UID_LEN} bytes, got {len(uid)}")
    return bytes(uid)


def _check_command(frame: FeigFrame) -> None:
    if frame.command != CMD_ISO_HOST:
        raise FrameFormatError(f"expected an ISO host command frame (0xB0), got 0x{frame.command:02X}")
