"""Object agents built from a deployment, as ``roomsense agent object`` builds them, run on the test router."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest
import zenoh

from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.object.build import build_object_agent
from roomsense.agents.runtime import open_session
from roomsense.protocol.deployment import Deployment


@dataclass
class RunningAgent:
    """An object agent started on a session of its own, its scan loop on a thread."""

    agent: ObjectAgent
    session: zenoh.Session
    thread: threading.Thread
    stopping: threading.Event = field(default_factory=threading.Event)

    def stop(self) -> None:
        """End the scan loop, close the agent (readers, reporter, declarations) and its session; idempotent."""
        if self.stopping.is_set():
            return
        self.stopping.set()
        self.thread.join(10)
        assert not self.thread.is_alive(), "the scan loop ends when told to"
        self.agent.close()
        self.session.close()


@pytest.fixture
def run_object(zenoh_endpoint: str) -> Iterator[Callable[..., RunningAgent]]:
    """``run_object(deployment, object_id="cart", **build_options)``: builds, starts and runs an object's agent."""
    running: list[RunningAgent] = []

    def start(deployment: Deployment, object_id: str = "cart", **options: object) -> RunningAgent:
        agent = build_object_agent(deployment, object_id, **options)  # type: ignore[arg-type]
        session = open_session(deployment, connect=[zenoh_endpoint])
        agent.start(session)
        stopping = threading.Event()
        thread = threading.Thread(target=agent.run, args=(stopping,), name=f"scan-{object_id}", daemon=True)
        handle = RunningAgent(agent, session, thread, stopping)
        running.append(handle)
        thread.start()
        return handle

    yield start
    for handle in reversed(running):
        handle.stop()
