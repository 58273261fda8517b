"""What the context state's tests share: successive poses of one object, and the zone of most of them."""

from __future__ import annotations

from typing import Any

import pytest

from roomsense.agents.context.state import ZoneShape
from roomsense.protocol.messages import Pose


class Poser:
    """Makes successive poses of one object with increasing seq and time."""

    def __init__(self, object_id: str) -> None:
        self.object_id = object_id
        self.seq = 0

    def __call__(self, x: float, y: float, heading: float | None = 0.0, sigma: float = 5.0) -> Pose:
        self.seq += 1
        return Pose(
            object=self.object_id,
            seq=self.seq,
            time=1000.0 + self.seq,
            x=x,
            y=y,
            heading=heading,
            sigma_xy=sigma,
            sigma_heading=None if heading is None else 2.0,
            readers=("R1", "R2", "R3", "R4"),
            estimator="rigid",
        )


def kinds(events: list[Any]) -> list[type]:
    return [type(event) for event in events]


@pytest.fixture
def square() -> ZoneShape:
    """A 1 m square zone at the origin."""
    return ZoneShape("square", ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)))
