"""The simulated devices themselves: scripts, fault plans, counters, and their transports' lifecycles."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import serial

from roomsense.agents.readers.simdevice import FaultPlan, FeigDevice, Rdm6300Device, Script, SimTag
from roomsense.agents.runtime.devices.transport import PtyTransport, TcpTransport
from roomsense.protocol.frames import rdm6300 as rdm

A = SimTag("1A62E3086C")
B = SimTag("0F00A1B2C3")


def test_script_plays_tags_over_time() -> None:
    script = Script([(1.0, A), (0.5, None), (2.0, B)])
    assert [script.tag_at(t) for t in (0.0, 0.99, 1.2, 1.6, 10.0)] == [A, A, None, B, B]
    looped = Script([(1.0, A), (1.0, B)], loop=True)
    assert [looped.tag_at(t) for t in (0.5, 1.5, 2.5)] == [A, B, A]
    assert Script([]).tag_at(1.0) is None


def test_fault_plan_validates_and_is_reproducible() -> None:
    with pytest.raises(ValueError, match="faults are checksum, truncated, garbage"):
        FaultPlan({"flip": 0.1})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match=r"rates in 0\.\.1"):
        FaultPlan({"checksum": 2.0})
    one, two = FaultPlan({"checksum": 0.3}, seed=5), FaultPlan({"checksum": 0.3}, seed=5)
    assert [one.draw() for _ in range(50)] == [two.draw() for _ in range(50)]


def test_inject_rejects_unknown_faults(tmp_path: Path) -> None:
    device = Rdm6300Device(PtyTransport(tmp_path / "R"))
    with pytest.raises(ValueError, match="unknown fault 'noise'"):
        device.inject("noise")  # type: ignore[arg-type]


def test_pty_device_bytes_reach_a_plain_serial_port(tmp_path: Path) -> None:
    with Rdm6300Device(PtyTransport(tmp_path / "R"), interval=0.001) as device:
        assert os.path.islink(device.url)
        port = serial.serial_for_url(device.url, timeout=1.0)
        try:
            device.show(A, frames=2)
            assert device.wait_until(lambda s: s.frames_ok == 2)
            assert port.read(28) == rdm.encode(A.uid) * 2
        finally:
            port.close()
    assert not os.path.lexists(tmp_path / "R")


def test_pty_restart_repoints_the_same_link(tmp_path: Path) -> None:
    transport = PtyTransport(tmp_path / "R")
    device = Rdm6300Device(transport)
    device.start()
    first = os.readlink(device.url)
    device.restart()
    assert os.readlink(device.url).startswith("/dev/pts/") and device.running
    device.stop()
    assert first.startswith("/dev/pts/") and not os.path.lexists(device.url)


def test_script_drives_a_device(tmp_path: Path) -> None:
    with Rdm6300Device(PtyTransport(tmp_path / "R"), interval=0.001, script=Script([(60.0, B)])) as device:
        port = serial.serial_for_url(device.url, timeout=1.0)
        try:
            assert device.wait_until(lambda s: s.frames_ok >= 1)
            assert port.read(14) == rdm.encode(B.uid)
        finally:
            port.close()


def test_tcp_device_without_a_client_drops_frames() -> None:
    with Rdm6300Device(TcpTransport(), interval=0.001) as device:
        device.show(A, frames=3)
        assert device.wait_until(lambda s: s.dropped == 3)
        assert device.sent.frames_ok == 0


def test_tcp_restart_keeps_the_port() -> None:
    device = FeigDevice(TcpTransport())
    device.start()
    url = device.url
    device.restart()
    try:
        assert device.url == url and url.startswith("socket://127.0.0.1:")
    finally:
        device.stop()
