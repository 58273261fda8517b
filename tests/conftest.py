"""Fixtures shared by every test package: free loopback ports and a real in-process Zenoh router."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import zenoh

from .support.network import free_port, loopback_config

__all__ = ["free_port", "loopback_config"]


@pytest.fixture
def zenoh_endpoint() -> Iterator[str]:
    """A real Zenoh router in this process, listening on a fresh loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(loopback_config("router", listen=[endpoint])):
        yield endpoint


@pytest.fixture
def zenoh_client(zenoh_endpoint: str) -> Iterator[zenoh.Session]:
    """A client session connected to :func:`zenoh_endpoint`, as a plain smart-room app would open it."""
    with zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as session:
        yield session
