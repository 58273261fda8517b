"""The object's pose estimator, bound once to its layout, the deployment's carpets and its tag map."""

from __future__ import annotations

from roomsense.agents.runtime import read_tag_map
from roomsense.protocol.deployment import Deployment, ObjectConfig
from roomsense.protocol.estimators import ESTIMATORS, carpet_named, estimate
from roomsense.protocol.messages import Pose, Scan

from .agent import Estimator
from .errors import ObjectAgentError


def make_estimator(deployment: Deployment, obj: ObjectConfig, name: str) -> Estimator:
    """A ``Scan -> Pose | None`` callable using the named estimator (``rigid`` or ``paper``).

    Each scan is solved on the carpet its reads lie on (:func:`~roomsense.protocol.estimators.carpet_named`;
    the object's own carpet until reads name another), and the pose carries that carpet's room: in a
    building, a pose on another room's carpet is how the agent learns that it was carried there. Bad reads
    (unknown tag, cell off the carpet, a read of another carpet) are dropped and flagged in the pose's
    ``quality`` (``"bad-read:<reader>"``) so the other readers still give a pose.
    """
    if name not in ESTIMATORS:
        raise ObjectAgentError(f"unknown estimator {name!r} for object {obj.id!r} (known: {', '.join(ESTIMATORS)})")
    first = deployment.carpet(obj.carpet)
    carpets = {carpet.id: carpet for carpet in deployment.carpets}
    tag_map = read_tag_map(deployment) or None
    room = deployment.room
    on = [first.id]

    def estimate_scan(scan: Scan) -> Pose | None:
        named = carpet_named(scan.reads, tag_map, on[0])
        carpet = carpets.get(named)
        if carpet is None:  # reads of a carpet the deployment does not know: solved (and flagged) on the last one
            carpet = carpets[on[0]]
        pose = estimate(
            obj,
            carpet,
            scan.reads,
            estimator=name,
            tag_map=tag_map,
            strict=False,
            time=scan.time,
            room=carpet.room or room,
        )
        if pose is not None:
            on[0] = carpet.id
        return pose

    return estimate_scan
