"""Fixtures for the context agent's tests: a deployment on the test router, sessions, scripted object agents."""

from __future__ import annotations

from pathlib import Path

import pytest

from ...support.rooms import write_deployment, zoned_room
from ...support.scripted import deployment, scripted, sessions, wait

__all__ = ["deployment", "deployment_dir", "scripted", "sessions", "wait"]

EASEL = """
[[objects]]
id = "easel"
a = 40.0
b = 40.0
readers = [{{ id = "R1", offset = [0.0, 0.0] }}]
kqml_reporter = "tester"
"""
"""An object without an agent of its own: the KQML agent registered as ``tester`` tells its poses."""

DEPLOYMENT = zoned_room("ctx", EASEL)


@pytest.fixture
def deployment_dir(tmp_path: Path, zenoh_endpoint: str) -> Path:
    return write_deployment(tmp_path / "deployment", DEPLOYMENT.format(endpoint=zenoh_endpoint))
