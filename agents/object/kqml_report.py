"""``--kqml-report``: the object's events also told to a KQML agent, the carpet paper's original transport.

The facts are the ones the room's KQML facilitator accepts as tells:
``(pose <obj> <x> <y> <heading|nil> <sigma_cm>)`` when the object appears, moves
or is placed, and ``(lifted <obj>)`` when it is lifted. Reader faults stay on
Zenoh only (the facilitator has no predicate for them). Telling never blocks
the scan loop: :class:`~roomsense.kqml.reporter.KqmlReporter` queues and sends
from its own thread, dropping (and counting) the oldest when the peer is gone.

The room's own context agent re-publishes every told pose on Zenoh (estimator
``kqml``), so aimed at it the object would appear twice; the option is meant
for KQML peers outside the Zenoh room, as in the paper's deployment.
"""

from __future__ import annotations

import logging
from typing import Any

from roomsense.kqml.reporter import KqmlReporter
from roomsense.protocol.messages import ObjectAppeared, ObjectLifted, ObjectMoved, ObjectPlaced

from .agent import ObjectAgentError

log = logging.getLogger(__name__)


def event_fact(event: Any) -> tuple[Any, ...] | None:
    """The KQML fact telling ``event``, or ``None`` for events KQML peers are not told."""
    if isinstance(event, (ObjectAppeared, ObjectMoved, ObjectPlaced)):
        pose = event.pose
        heading = None if pose.heading is None else round(pose.heading, 2)
        return ("pose", event.object, round(pose.x, 2), round(pose.y, 2), heading, round(pose.sigma_xy, 2))
    if isinstance(event, ObjectLifted):
        return ("lifted", event.object)
    return None


def parse_target(target: str) -> tuple[str, int]:
    """``HOST:PORT`` (``:PORT`` means 127.0.0.1)."""
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ObjectAgentError(f"--kqml-report {target!r} must be HOST:PORT")
    return host or "127.0.0.1", int(port)


class EventReporter:
    """Tells each event it is called with to a KQML agent at ``HOST:PORT`` as ``sender``."""

    def __init__(self, target: str, sender: str, *, secret: str | None = None) -> None:
        host, port = parse_target(target)
        self.reporter = KqmlReporter(host, port, sender, secret=secret)
        self.told = 0

    def __call__(self, event: Any) -> None:
        fact = event_fact(event)
        if fact is None:
            return
        self.reporter.report(fact)
        self.told += 1

    @property
    def dropped(self) -> int:
        return self.reporter.dropped

    def close(self) -> None:
        self.reporter.close()
