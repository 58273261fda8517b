"""Simulated reader devices on real pty pairs and TCP sockets, and drivers opened on them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from roomsense.agents.readers.simdevice import FeigDevice, Rdm6300Device
from roomsense.agents.runtime.devices.transport import PtyTransport, TcpTransport


@pytest.fixture
def rdm_pty(tmp_path: Path) -> Iterator[Rdm6300Device]:
    device = Rdm6300Device(PtyTransport(tmp_path / "R1"), interval=0.002, seed=1)
    device.start()
    yield device
    device.stop()


@pytest.fixture
def rdm_tcp() -> Iterator[Rdm6300Device]:
    device = Rdm6300Device(TcpTransport(), interval=0.002, seed=2)
    device.start()
    yield device
    device.stop()


@pytest.fixture
def feig_pty(tmp_path: Path) -> Iterator[FeigDevice]:
    device = FeigDevice(PtyTransport(tmp_path / "R2"), seed=3)
    device.start()
    yield device
    device.stop()


@pytest.fixture
def feig_tcp() -> Iterator[FeigDevice]:
    device = FeigDevice(TcpTransport(), seed=4)
    device.start()
    yield device
    device.stop()
