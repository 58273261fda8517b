"""Errors of the frame codecs."""

from __future__ import annotations

from roomsense.protocol.errors import ProtocolError


class FrameFormatError(ProtocolError, ValueError):
    """Bytes or values that cannot form a valid frame (raised by encoders and one-shot decoders)."""
