"""Publishing a terminal's position: the LocationEstimate on its location key and a Pose for the room."""

from __future__ import annotations

import msgspec
import zenoh

from roomsense.agents.runtime import Bus
from roomsense.protocol import codec
from roomsense.protocol.messages import LocationEstimate, Pose

TERMINAL_READER = "reader"


def estimate_to_pose(estimate: LocationEstimate, room: str = "") -> Pose:
    """The estimate as a Pose (no heading: a single reader cannot know it); sigma is the error estimate in cm."""
    return Pose(
        object=estimate.terminal,
        seq=estimate.seq,
        time=estimate.time,
        x=estimate.x,
        y=estimate.y,
        heading=None,
        sigma_xy=float(estimate.error_estimate or 0.0),
        sigma_heading=None,
        readers=(TERMINAL_READER,),
        estimator=estimate.algorithm,
        hlc=estimate.hlc,
        quality=estimate.quality,
        room=room,
    )


def stamp_estimate(bus: Bus, estimate: LocationEstimate) -> tuple[LocationEstimate, zenoh.Timestamp]:
    """The estimate with a fresh HLC time when its tag list carried none, and the sample timestamp."""
    now, hlc, timestamp = bus.stamp()
    if estimate.time <= 0 or not estimate.hlc:
        estimate = msgspec.structs.replace(estimate, time=now, hlc=hlc)
    return estimate, timestamp


def publish_estimate(
    bus: Bus, estimate: LocationEstimate, *, room: str = "", fmt: codec.Format = "json"
) -> LocationEstimate:
    """Put the estimate on ``location/<terminal>/estimate`` and its Pose on ``objects/<terminal>/pose``."""
    estimate, timestamp = stamp_estimate(bus, estimate)
    keys = bus.keys
    bus.put(keys.location(estimate.terminal, "estimate"), estimate, fmt=fmt, timestamp=timestamp)
    bus.put(keys.object_pose(estimate.terminal), estimate_to_pose(estimate, room), fmt=fmt, timestamp=timestamp)
    return estimate
