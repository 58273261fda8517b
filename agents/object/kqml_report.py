"""``--kqml-report``: the object's events also told to a KQML agent, the carpet paper's original transport.

The facts are the ones the room's KQML facilitator accepts as tells:
``(pose <obj> <x> <y> <heading|nil> <sigma_cm>)`` when the object appears, moves
or is placed, and ``(lifted <obj>)`` when it is lifted. Reader faults stay on
Zenoh only (the facilitator has no predicate for them). Telling never blocks
the scan loop: :class:`~roomsense.agents.runtime.kqml.KqmlTeller` queues and
sends from its own thread, dropping (and counting) the oldest when the peer is gone.

The option is meant for KQML peers outside the Zenoh room, as in the paper's
deployment: the room's own facilitator refuses tells of poses for an object that
has an agent of its own (only a KQML agent the deployment names as an object's
``kqml_reporter`` tells its poses, for an object without an agent).
"""

from __future__ import annotations

from typing import Any

from roomsense.agents.runtime.kqml import KqmlTeller, kqml_secret
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import ObjectAppeared, ObjectLifted, ObjectMoved, ObjectPlaced


def event_fact(event: Any) -> tuple[Any, ...] | None:
    """The KQML fact telling ``event``, or ``None`` for events KQML peers are not told."""
    if isinstance(event, (ObjectAppeared, ObjectMoved, ObjectPlaced)):
        pose = event.pose
        heading = None if pose.heading is None else round(pose.heading, 2)
        return ("pose", event.object, round(pose.x, 2), round(pose.y, 2), heading, round(pose.sigma_xy, 2))
    if isinstance(event, ObjectLifted):
        return ("lifted", event.object)
    return None


class EventReporter:
    """An object agent's ``reporter``: tells the fact of each event it is called with, through ``teller``."""

    def __init__(self, teller: KqmlTeller) -> None:
        self.teller = teller

    def __call__(self, event: Any) -> None:
        fact = event_fact(event)
        if fact is not None:
            self.teller.tell(fact)

    @property
    def told(self) -> int:
        return self.teller.told

    @property
    def dropped(self) -> int:
        return self.teller.dropped

    def close(self) -> None:
        self.teller.close()


def event_reporter(deployment: Deployment, target: str, object_id: str) -> EventReporter | None:
    """A reporter telling ``object_id``'s events to ``HOST:PORT`` with the room's KQML secret; ``None`` without one."""
    if not target:
        return None
    teller = KqmlTeller(
        target,
        object_id,
        secret=kqml_secret(deployment),
        what="--kqml-report",
        deployment=deployment,
        agent=("object", object_id),
    )
    return EventReporter(teller)
