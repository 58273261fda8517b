"""What the validation tests share: the smart room with its carpet, zones and objects, a clock, stamps and poses."""

from __future__ import annotations

from typing import Any

from roomsense.protocol import codec
from roomsense.protocol.messages import Pose

from ..conftest import SMART_ROOM

NOW = 1_797_354_000.0
"""The receiver's clock in these tests (Unix seconds)."""
SOURCE = "b7ca3b6450a6437ccf4319f73713b11d"
OTHER = "f4c56a2ef35100f7444a8509d7fa2a57"
ROOM = SMART_ROOM
"""deployments/smart-room: bounds x -100..400, y -100..420 cm (carpet 300 x 180, zones up to y 320, margin 100)."""


def hlc(t: float = NOW, source: str = SOURCE) -> str:
    """The text of a Zenoh timestamp at ``t`` from ``source``."""
    seconds = int(t)
    return f"{(seconds << 32) | int((t - seconds) * 2**32)}/{source}"


def pose(object_id: str = "stand", **fields: Any) -> Pose:
    values: dict[str, Any] = {
        "object": object_id,
        "seq": int(NOW * 1000) - 5000,
        "time": NOW - 0.5,
        "x": 42.75,
        "y": 35.6,
        "heading": 90.0,
        "sigma_xy": 2.0,
        "sigma_heading": 1.5,
        "readers": ("R1", "R2", "R3", "R4"),
        "estimator": "rigid",
        "hlc": hlc(NOW - 0.5),
    }
    values.update(fields)
    return Pose(**values)


def payload(message: Any) -> bytes:
    return codec.encode(message)
