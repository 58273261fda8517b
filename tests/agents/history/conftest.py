"""Fixtures of the history store's tests: a deployment on the test router, sessions, scripted objects, a store."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from roomsense.agents.history.backends.sqlite import SqliteBackend

from ...support.rooms import write_deployment, zoned_room
from ...support.scripted import deployment, scripted, sessions, wait

__all__ = ["deployment", "deployment_dir", "scripted", "sessions", "sqlite_backend", "wait"]

DEPLOYMENT = zoned_room(
    "hist", "\n[history]\nbatch_rows = 500\nbatch_ms = 20.0\nspool_rows = 100\nhealth_check_s = 0.5\n"
)


@pytest.fixture
def deployment_dir(tmp_path: Path, zenoh_endpoint: str) -> Path:
    return write_deployment(tmp_path / "deployment", DEPLOYMENT.format(endpoint=zenoh_endpoint))


@pytest.fixture
def sqlite_backend(tmp_path: Path) -> Iterator[SqliteBackend]:
    """A SQLite history backend in a fresh file; closed after the test (and after the agents using it)."""
    backend = SqliteBackend(f"sqlite:///{tmp_path}/history.sqlite3")
    yield backend
    backend.close()
