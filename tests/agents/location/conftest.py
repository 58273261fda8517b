"""Fixtures of the location wing's tests: the tag-grid room on the test router, an app session and collectors."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from roomsense.agents.runtime import Item, SampleWorker, load_deployment, open_session
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment


@pytest.fixture
def tag_grid_dir() -> Path:
    """The folder of ``deployments/tag-grid``."""
    return Path(__file__).resolve().parents[3] / "deployments" / "tag-grid"


@pytest.fixture
def tag_grid(tag_grid_dir: Path, zenoh_endpoint: str) -> Deployment:
    """``deployments/tag-grid``, connecting to the test router."""
    deployment = load_deployment(tag_grid_dir)
    return msgspec.structs.replace(
        deployment, zenoh=msgspec.structs.replace(deployment.zenoh, connect=(zenoh_endpoint,))
    )


@pytest.fixture
def app(tag_grid: Deployment) -> Iterator[zenoh.Session]:
    """A session of an application of the room (subscribing, querying, putting)."""
    with open_session(tag_grid) as session:
        yield session


class Collector:
    """Decodes every sample on a key into a list, off the receive path."""

    def __init__(self, session: zenoh.Session, key: str, kind: type) -> None:
        self.items: list[Any] = []
        self._lock = threading.Lock()
        self._kind = kind
        self.worker = SampleWorker(self._add, name=f"collect-{key}")
        self.subscriber = session.declare_subscriber(key, self.worker.on_sample)

    def _add(self, item: Item) -> None:
        message = codec.decode(item.payload, self._kind, codec.format_of(item.encoding))
        with self._lock:
            self.items.append(message)

    def close(self) -> None:
        self.subscriber.undeclare()
        self.worker.close()


@pytest.fixture
def collect(app: zenoh.Session) -> Iterator[Callable[[str, type], Collector]]:
    """``collect(key, kind)``: a :class:`Collector` on the app session, closed at the end of the test."""
    made: list[Collector] = []

    def make(key: str, kind: type) -> Collector:
        made.append(Collector(app, key, kind))
        return made[-1]

    yield make
    for collector in made:
        collector.close()
