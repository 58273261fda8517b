"""Publishing a terminal's position: the LocationEstimate on its location key and a Pose for the room."""

from __future__ import annotations

import msgspec
import zenoh

from roomsense.agents.session import put_message, stamp
from roomsense.protocol.keys import Keys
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


def stamp_estimate(session: zenoh.Session, estimate: LocationEstimate) -> tuple[LocationEstimate, zenoh.Timestamp]:
    """The estimate with a fresh HLC time when its tag list carried none, and the sample timestamp."""
    now, hlc, timestamp = stamp(session)
    if estimate.time <= 0 or not estimate.hlc:
        estimate = msgspec.structs.replace(estimate, time=now, hlc=hlc)
    return estimate, timestamp


def publish_estimate(
    session: zenoh.Session, keys: Keys, estimate: LocationEstimate, *, room: str = "", fmt: str = "json"
) -> LocationEstimate:
    """Put the estimate on ``location/<terminal>/estimate`` and its Pose on ``objects/<terminal>/pose``."""
    estimate, timestamp = stamp_estimate(session, estimate)
    put_message(session, keys.location(estimate.terminal, "estimate"), estimate, fmt=fmt, timestamp=timestamp)  # type: ignore[arg-type]
    put_message(
        session,
        keys.object_pose(estimate.terminal),
        estimate_to_pose(estimate, room),
        fmt=fmt,
        timestamp=timestamp,  # type: ignore[arg-type]
    )
    return estimate
