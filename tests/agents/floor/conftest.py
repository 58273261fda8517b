"""Fixtures of the floor wing's tests: the fast test floor, parsed or as a deployment folder on disk."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from roomsense.protocol.deployment import Deployment, parse_deployment

from .floorkit import fast_floor_text


@pytest.fixture
def fast_floor(zenoh_endpoint: str, tmp_path: Path) -> Callable[..., Deployment]:
    """``fast_floor(error_rate=0.1108)``: the fast floor on the test router, its registry in ``tmp_path``."""

    def make(error_rate: float = 0.1108) -> Deployment:
        return parse_deployment(fast_floor_text(zenoh_endpoint, tmp_path / "students.sqlite3", error_rate))

    return make


@pytest.fixture
def fast_floor_dir(zenoh_endpoint: str, tmp_path: Path) -> Path:
    """The fast floor as a deployment folder, for agents run as real processes."""
    folder = tmp_path / "deployment"
    folder.mkdir()
    (folder / "deployment.toml").write_text(fast_floor_text(zenoh_endpoint, folder / "students.sqlite3", 0.1108))
    return folder
