"""The object's pose estimator, bound once to its layout, carpet and tag map."""

from __future__ import annotations

from roomsense.agents.runtime import read_tag_map
from roomsense.protocol.deployment import Deployment, ObjectConfig
from roomsense.protocol.estimators import ESTIMATORS, estimate
from roomsense.protocol.messages import Pose, Scan

from .agent import Estimator
from .errors import ObjectAgentError


def make_estimator(deployment: Deployment, obj: ObjectConfig, name: str) -> Estimator:
    """A ``Scan -> Pose | None`` callable using the named estimator (``rigid`` or ``paper``).

    Bad reads (unknown tag, cell off the carpet) are dropped and flagged in the
    pose's ``quality`` (``"bad-read:<reader>"``) so the other readers still give a pose.
    """
    if name not in ESTIMATORS:
        raise ObjectAgentError(f"unknown estimator {name!r} for object {obj.id!r} (known: {', '.join(ESTIMATORS)})")
    carpet = deployment.carpet(obj.carpet)
    tag_map = read_tag_map(deployment) or None
    room = deployment.room

    def estimate_scan(scan: Scan) -> Pose | None:
        return estimate(
            obj, carpet, scan.reads, estimator=name, tag_map=tag_map, strict=False, time=scan.time, room=room
        )

    return estimate_scan
