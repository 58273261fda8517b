"""What an incremental parser reports about bytes it had to throw away."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

RejectKind = Literal["checksum", "truncated", "garbage"]


@dataclass(frozen=True, slots=True)
class Reject:
    """Bytes a parser skipped: a frame with a bad checksum, a frame cut short, or bytes outside any frame."""

    kind: RejectKind
    data: bytes
    reason: str = ""


@dataclass(slots=True)
class ParserCounts:
    """What one parser has accepted and thrown away so far."""

    frames: int = 0
    bad_checksum: int = 0
    truncated: int = 0
    garbage_bytes: int = 0
