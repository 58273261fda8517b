"""Byte-level frame encoders and decoders of RFID readers: pure functions and incremental parsers, no I/O."""

from .errors import FrameFormatError
from .feig import FeigFrame, FeigFrameParser, crc16_mcrf4xx
from .rdm6300 import Rdm6300Frame, Rdm6300Parser
from .reject import Reject, RejectKind
from .tagmemory import decode_cell_block, encode_cell_block

__all__ = [
    "FeigFrame",
    "FeigFrameParser",
    "FrameFormatError",
    "Rdm6300Frame",
    "Rdm6300Parser",
    "Reject",
    "RejectKind",
    "crc16_mcrf4xx",
    "decode_cell_block",
    "encode_cell_block",
]
