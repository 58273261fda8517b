"""Rooms for the recording tests: the smart room's deployment under a room name of the test's, on the test router."""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.recording.replayer import Replayer
from roomsense.agents.runtime import load_deployment, open_session
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import SCHEMAS, ContextEvent

from ...support.rooms import write_deployment

ROOT = Path(__file__).resolve().parents[3]
SMART_ROOM = ROOT / "deployments" / "smart-room"
RECORDINGS = SMART_ROOM / "recordings"


def smart_room(room: str, endpoint: str) -> str:
    """``deployments/smart-room``'s text as room ``room`` (prefix ``lab/<room>``) on ``endpoint``, without KQML."""
    text = (SMART_ROOM / "deployment.toml").read_text()
    text = text.replace('room = "smart-room"', f'room = "{room}"', 1)
    text = re.sub(r"^connect = .*$", f'connect = ["{endpoint}"]', text, count=1, flags=re.M)
    text = re.sub(r"^router_listen = .*$", "router_listen = []", text, count=1, flags=re.M)
    return re.sub(r"\[kqml\]\nhost = .*\nport = .*\n", "[kqml]\nenabled = false\n", text, count=1)


@pytest.fixture
def room(tmp_path: Path, zenoh_endpoint: str) -> Callable[[str], Deployment]:
    """``room(name)``: the smart room as ``lab/<name>`` on the test router, in a folder of its own."""

    def make(name: str) -> Deployment:
        return load_deployment(write_deployment(tmp_path / name, smart_room(name, zenoh_endpoint)))

    return make


@pytest.fixture
def sessions(
    zenoh_endpoint: str, tmp_path: Path, room: Callable[[str], Deployment]
) -> Iterator[Callable[[], zenoh.Session]]:
    """Opens client sessions on the test router; all are closed at the end of the test."""
    opened: list[zenoh.Session] = []
    any_room = room("sessions")

    def open_one() -> zenoh.Session:
        session = open_session(any_room)
        opened.append(session)
        return session

    yield open_one
    for session in reversed(opened):
        session.close()


class Collected:
    """Decoded messages of one key expression, collected on Zenoh's thread."""

    def __init__(self, session: zenoh.Session, key: str, kind: Any = ContextEvent) -> None:
        self.messages: list[Any] = []
        self.samples: list[zenoh.Sample] = []
        self._lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            message = codec.decode(sample.payload.to_bytes(), kind, codec.format_of(str(sample.encoding)))
            with self._lock:
                self.messages.append(message)
                self.samples.append(sample)

        self.subscriber = session.declare_subscriber(key, on_sample)

    def types(self, object_id: str | None = None) -> list[str]:
        with self._lock:
            return [SCHEMAS[type(m)] for m in self.messages if object_id is None or m.object == object_id]

    def of(self, object_id: str) -> list[Any]:
        with self._lock:
            return [m for m in self.messages if m.object == object_id]

    def named(self, object_id: str) -> list[tuple[str, Any]]:
        """``(schema, message)`` of ``object_id``'s messages, in arrival order."""
        with self._lock:
            return [(SCHEMAS[type(m)], m) for m in self.messages if m.object == object_id]


def replay(deployment: Deployment, session: zenoh.Session, recording: Path, **options: Any) -> Replayer:
    """Replays ``recording`` into ``deployment``'s prefix on ``session`` to its end; returns the closed replayer."""
    replayer = Replayer(deployment, recording, prefix=deployment.keys.prefix, **options)
    with replayer.start(session):
        replayer.run(threading.Event())
    return replayer
