"""Fixtures shared by every test package: free loopback ports and a real in-process Zenoh router."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
import zenoh


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def loopback_config(mode: str, *, listen: list[str] | None = None, connect: list[str] | None = None):
    conf = zenoh.Config()
    conf.insert_json5("mode", f'"{mode}"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/delay", "0")
    conf.insert_json5("listen/endpoints", str(listen or []).replace("'", '"'))
    conf.insert_json5("connect/endpoints", str(connect or []).replace("'", '"'))
    return conf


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
