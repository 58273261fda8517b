"""Fixtures of the tests that drive the context agent and the history store: sessions and scripted object agents.

A test package's conftest imports these fixtures and defines ``deployment_dir``, the folder of its room.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import pytest
import zenoh

from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.runtime import load_deployment, open_session, stamp
from roomsense.protocol.deployment import Deployment, ObjectConfig, ReaderConfig
from roomsense.protocol.messages import Pose, Scan, TagRead

from .waiting import wait_for


@pytest.fixture
def deployment(deployment_dir: Path) -> Deployment:
    return load_deployment(deployment_dir)


@pytest.fixture
def sessions(deployment: Deployment) -> Iterator[Callable[[], zenoh.Session]]:
    """Opens client sessions on the test router; all are closed at the end of the test."""
    opened: list[zenoh.Session] = []

    def open_one() -> zenoh.Session:
        session = open_session(deployment)
        opened.append(session)
        return session

    yield open_one
    for session in reversed(opened):
        session.close()


class ScriptedObject:
    """A real object agent whose estimator returns the pose the test sets (no readers, no motion model)."""

    def __init__(
        self,
        session: zenoh.Session,
        deployment: Deployment,
        object_id: str,
        *,
        exclusive: bool = True,
        **options: object,
    ) -> None:
        """``exclusive=False`` makes a second agent for a live id (as a program that does not check would be)."""
        self.session = session
        self.object_id = object_id
        self._next: Pose | None = None
        obj = ObjectConfig(id=object_id, a=40.0, b=40.0, readers=(ReaderConfig(id="R1", offset=(0.0, 0.0)),))
        options.setdefault("keepalive_s", 3600.0)
        settings = deployment.agent
        if "ring_size" in options:
            settings = msgspec.structs.replace(settings, ring_size=int(options.pop("ring_size")))  # type: ignore[call-overload]
        agent = ObjectAgent(deployment, obj, self._estimate, settings=settings, **options)  # type: ignore[arg-type]
        agent.exclusive = exclusive  # type: ignore[misc]
        self.agent = agent.start(session)

    def _estimate(self, _scan: Scan) -> Pose | None:
        return self._next

    def place(self, x: float, y: float, heading: float | None = 0.0, sigma: float = 2.0) -> list[object]:
        self._next = Pose(
            object=self.object_id,
            seq=0,
            time=0.0,
            x=x,
            y=y,
            heading=heading,
            sigma_xy=sigma,
            sigma_heading=None if heading is None else 1.0,
            readers=("R1",),
            estimator="scripted",
        )
        now, _, timestamp = stamp(self.session)
        scan = Scan(object=self.object_id, seq=self.agent.next_scan_seq(), time=now, reads=(TagRead("R1", now),))
        return self.agent.process(scan, timestamp)

    def close(self) -> None:
        self.agent.close()


@pytest.fixture
def scripted(deployment: Deployment, sessions: Callable[[], zenoh.Session]) -> Iterator[Callable[..., ScriptedObject]]:
    made: list[ScriptedObject] = []
    session = sessions()

    def make(object_id: str, **options: object) -> ScriptedObject:
        obj = ScriptedObject(session, deployment, object_id, **options)
        made.append(obj)
        return obj

    yield make
    for obj in made:
        obj.close()


@pytest.fixture
def wait() -> Callable[..., object]:
    return wait_for
