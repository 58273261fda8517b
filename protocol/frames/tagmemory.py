"""The carpet tag's memory layout: where (m, n, x, y) lives in an ISO 15693 tag.

Block 0 (4 bytes, the block size of Tag-it HF-I and ICODE SLIX) holds one unsigned byte each, in the
order a FEIG reader delivers the block (MSB first)::

    byte  0   1   2   3
          m   n   x   y          e.g. (2, 1, 2, 11) → 02 01 02 0B

All four are 1-based (1…255) as in the carpet paper. A block of four zero bytes is a blank tag (no cell
written: the UID is then looked up in the deployment's tag map). Any other block with a zero byte is
rejected as corrupt. Tags are written with the same reader's Write Multiple Blocks in the same order,
so the layout round-trips whatever the transponder's on-air byte order is.
"""

from __future__ import annotations

from roomsense.protocol.messages import CarpetCell

from .errors import FrameFormatError

CELL_BLOCK = 0
CELL_BLOCK_SIZE = 4


def encode_cell_block(cell: CarpetCell) -> bytes:
    values = (cell.m, cell.n, cell.x, cell.y)
    if not all(1 <= value <= 0xFF for value in values):
        raise FrameFormatError(f"cell {values} does not fit the tag layout (each of m, n, x, y in 1..255)")
    return bytes(values)


def decode_cell_block(block: bytes, carpet: str = "") -> CarpetCell | None:
    """The cell a tag stores, ``None`` for a blank tag; raises :class:`FrameFormatError` if corrupt."""
    if len(block) < CELL_BLOCK_SIZE:
        raise FrameFormatError(f"cell block needs {CELL_BLOCK_SIZE} bytes, got {len(block)}")
    m, n, x, y = block[:CELL_BLOCK_SIZE]
    if m == n == x == y == 0:
        return None
    if 0 in (m, n, x, y):
        raise FrameFormatError(f"cell block {block[:CELL_BLOCK_SIZE].hex(' ')} has a zero index (all are 1-based)")
    return CarpetCell(m, n, x, y, carpet=carpet)
