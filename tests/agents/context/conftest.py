"""Fixtures for the context agent's tests: a deployment on the test router, sessions, scripted object agents."""

from __future__ import annotations

from pathlib import Path

import pytest

from ...support.rooms import write_deployment, zoned_room
from ...support.scripted import deployment, scripted, sessions, wait

__all__ = ["deployment", "deployment_dir", "scripted", "sessions", "wait"]

DEPLOYMENT = zoned_room("ctx")


@pytest.fixture
def deployment_dir(tmp_path: Path, zenoh_endpoint: str) -> Path:
    return write_deployment(tmp_path / "deployment", DEPLOYMENT.format(endpoint=zenoh_endpoint))
