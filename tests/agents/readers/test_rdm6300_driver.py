"""The RDM6300 driver against its simulated device over a pty, loop:// and socket://, faults included."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from roomsense.agents.readers.rdm6300 import Rdm6300Reader
from roomsense.agents.readers.simdevice import FaultPlan, Rdm6300Device, SentCounts, SimTag
from roomsense.agents.runtime import read_tag_map
from roomsense.agents.runtime.devices import DeviceContext, ReaderDisconnected, ReaderSpecError, open_reader
from roomsense.agents.runtime.devices.transport import PtyTransport, SerialPortTransport
from roomsense.protocol.messages import CarpetCell

EM_TAG = SimTag("1A62E3086C")
EM_OTHER = SimTag("0F00A1B2C3")
CELL = CarpetCell(1, 2, 3, 4)


def sent_total(sent: SentCounts) -> int:
    return sent.frames_ok + sent.bad_checksum + sent.truncated


def drain(reader: Rdm6300Reader, device: Rdm6300Device, frames: int) -> list:
    """Let the device send ``frames`` frames, then scan until the driver has seen every good one."""
    assert device.wait_until(lambda s: sent_total(s) == frames)
    reads = []
    for _ in range(200):
        if reader.stats.frames_ok >= device.sent.frames_ok:
            break
        read = reader.scan(0.05)
        if read is not None:
            reads.append(read)
    return reads


def wait_for_bytes(reader: Rdm6300Reader, count: int) -> None:
    """The pty hands written bytes to the reading side asynchronously: wait until ``count`` are readable."""
    deadline = time.monotonic() + 5.0
    while reader.port.in_waiting < count:
        assert time.monotonic() < deadline, f"only {reader.port.in_waiting} of {count} bytes arrived"
        time.sleep(0.001)


def assert_counts_match(reader: Rdm6300Reader, sent: SentCounts) -> None:
    stats = reader.stats
    assert (stats.frames_ok, stats.bad_checksum, stats.truncated, stats.garbage_bytes) == (
        sent.frames_ok,
        sent.bad_checksum,
        sent.truncated,
        sent.garbage_bytes,
    )


def test_pty_reads_map_to_carpet_cells(rdm_pty: Rdm6300Device) -> None:
    with open_reader(
        f"rdm6300://{rdm_pty.url}", DeviceContext(name="R1", tag_map={EM_TAG.uid.lower(): CELL}, carpet="main")
    ) as reader:
        rdm_pty.show(EM_TAG, frames=5)
        reads = drain(reader, rdm_pty, 5)
    assert reads, "the tag in the field was read"
    assert {(r.reader, r.uid, r.cell) for r in reads} == {("R1", EM_TAG.uid, CarpetCell(1, 2, 3, 4, carpet="main"))}


def test_pty_unmapped_uid_has_no_cell(rdm_pty: Rdm6300Device) -> None:
    with open_reader(f"rdm6300://{rdm_pty.url}", DeviceContext(name="R1")) as reader:
        rdm_pty.show(EM_OTHER, frames=2)
        reads = drain(reader, rdm_pty, 2)
    assert reads and all(r.uid == EM_OTHER.uid and r.cell is None for r in reads)


def test_pty_corrupted_frames_are_counted_and_good_ones_all_arrive(rdm_pty: Rdm6300Device) -> None:
    rdm_pty.inject("checksum", "garbage", "truncated", "checksum", "truncated", "garbage")
    with open_reader(f"rdm6300://{rdm_pty.url}", DeviceContext(name="R1")) as reader:
        rdm_pty.show(EM_TAG, frames=40)
        reads = drain(reader, rdm_pty, 40)
        sent = rdm_pty.sent
        assert (sent.bad_checksum, sent.truncated) == (2, 2) and sent.garbage_bytes > 0
        assert_counts_match(reader, sent)
        assert reader.stats.bad_frames == 4
    assert all(r.uid == EM_TAG.uid for r in reads)


def test_pty_random_fault_rates_match_device_counts(tmp_path: Path) -> None:
    plan = FaultPlan({"checksum": 0.1, "truncated": 0.1, "garbage": 0.1}, seed=7)
    device = Rdm6300Device(PtyTransport(tmp_path / "R1"), interval=0.001, faults=plan, seed=7)
    with device, open_reader(f"rdm6300://{device.url}", DeviceContext(name="R1")) as reader:
        device.show(EM_TAG, frames=300)
        drain(reader, device, 300)
        assert_counts_match(reader, device.sent)
        assert device.sent.bad_checksum > 0 and device.sent.truncated > 0


def test_pty_binary_clone_variant(tmp_path: Path) -> None:
    with Rdm6300Device(PtyTransport(tmp_path / "R1"), interval=0.002, variant="binary") as device:
        device.inject("checksum", "truncated")
        with open_reader(f"rdm6300://{device.url}", DeviceContext(name="R1")) as reader:
            device.show(EM_TAG, frames=10)
            reads = drain(reader, device, 10)
            assert_counts_match(reader, device.sent)
    assert reads and all(r.uid == EM_TAG.uid for r in reads)


def test_no_tag_is_none(rdm_pty: Rdm6300Device) -> None:
    with open_reader(f"rdm6300://{rdm_pty.url}", DeviceContext(name="R1")) as reader:
        assert reader.scan(0.05) is None
        assert reader.stats.no_tag == 1


def test_scan_returns_the_latest_tag_buffered(rdm_pty: Rdm6300Device) -> None:
    with open_reader(f"rdm6300://{rdm_pty.url}", DeviceContext(name="R1")) as reader:
        rdm_pty.show(EM_OTHER, frames=3)
        assert rdm_pty.wait_until(lambda s: s.frames_ok == 3)
        rdm_pty.show(EM_TAG, frames=3)
        assert rdm_pty.wait_until(lambda s: s.frames_ok == 6)
        wait_for_bytes(reader, 6 * 14)
        read = reader.scan(0.2)
        assert read is not None and read.uid == EM_TAG.uid
        assert reader.stats.frames_ok == 6
        assert reader.scan(0.02) is None


def test_loop_url_with_the_device_writing_into_the_port() -> None:
    with open_reader("rdm6300:loop://", DeviceContext(name="R1", tag_map={EM_TAG.uid: CELL})) as reader:
        device = Rdm6300Device(SerialPortTransport(reader.port), interval=0.001, seed=5)
        with device:
            device.inject("garbage", "checksum", "truncated")
            device.show(EM_TAG, frames=20)
            reads = drain(reader, device, 20)
            assert_counts_match(reader, device.sent)
    assert reads and all(r.cell == CELL for r in reads)


def test_socket_url(rdm_tcp: Rdm6300Device) -> None:
    with open_reader(f"rdm6300:{rdm_tcp.url}", DeviceContext(name="R1")) as reader:
        assert rdm_tcp.wait_until(lambda s: rdm_tcp.transport.connected, timeout=5.0)  # type: ignore[attr-defined]
        rdm_tcp.inject("truncated", "checksum", "garbage")
        rdm_tcp.show(EM_TAG, frames=15)
        reads = drain(reader, rdm_tcp, 15)
        assert_counts_match(reader, rdm_tcp.sent)
    assert reads and all(r.uid == EM_TAG.uid for r in reads)


def test_device_gone_raises_disconnected_and_reopen_at_the_same_path_reconnects(rdm_pty: Rdm6300Device) -> None:
    reader = open_reader(f"rdm6300://{rdm_pty.url}", DeviceContext(name="R1"))
    try:
        rdm_pty.show(EM_TAG, frames=2)
        assert drain(reader, rdm_pty, 2)
        rdm_pty.stop()
        with pytest.raises(ReaderDisconnected, match="R1") as info:
            reader.scan(0.2)
        assert (info.value.reader, info.value.url) == ("R1", rdm_pty.url)
        assert not reader.is_open and reader.stats.disconnects == 1
        with pytest.raises(ReaderDisconnected, match="not open"):
            reader.scan(0.01)
        with pytest.raises(ReaderDisconnected, match="cannot open"):
            reader.reopen()
        rdm_pty.start()
        reader.reopen()
        assert reader.stats.reconnects == 1
        rdm_pty.show(EM_TAG, frames=3)
        read = None
        for _ in range(50):
            read = reader.scan(0.2)
            if read is not None:
                break
        assert read is not None and read.uid == EM_TAG.uid
    finally:
        reader.close()


def test_socket_device_restart_on_the_same_port(rdm_tcp: Rdm6300Device) -> None:
    reader = open_reader(f"rdm6300:{rdm_tcp.url}", DeviceContext(name="R1"))
    try:
        rdm_tcp.stop()
        with pytest.raises(ReaderDisconnected):
            for _ in range(50):
                reader.scan(0.05)
        rdm_tcp.start()
        reader.reopen()
        rdm_tcp.show(EM_TAG)
        read = None
        for _ in range(50):
            read = reader.scan(0.2)
            if read is not None:
                break
        assert read is not None and read.uid == EM_TAG.uid
    finally:
        reader.close()


def test_lazy_reader_starts_closed(tmp_path: Path) -> None:
    reader = open_reader(f"rdm6300://{tmp_path / 'nothing'}", DeviceContext(name="R9"), lazy=True)
    assert not reader.is_open
    with pytest.raises(ReaderDisconnected, match="R9"):
        reader.scan(0.01)
    with pytest.raises(ReaderDisconnected, match="cannot open"):
        open_reader(f"rdm6300://{tmp_path / 'nothing'}", DeviceContext(name="R9"))


def test_deployment_tag_map_feeds_the_driver() -> None:
    from roomsense.protocol.deployment import parse_deployment

    deployment = parse_deployment(
        """
        site = "lab"
        room = "r"
        [[carpets]]
        id = "main"
        pad_width = 60.0
        pad_height = 60.0
        tag_width = 8.5
        tag_height = 5.5
        pads_m = 2
        pads_n = 2
        columns = 7
        rows = 11
        [[tags]]
        uid = "1a62e3086c"
        cell = [2, 1, 2, 11]
        carpet = "main"
        """
    )
    with open_reader("rdm6300:loop://", DeviceContext(name="R1", tag_map=read_tag_map(deployment))) as reader:
        device = Rdm6300Device(SerialPortTransport(reader.port), interval=0.001)
        with device:
            device.show(EM_TAG, frames=1)
            reads = drain(reader, device, 1)
    assert [r.cell for r in reads] == [CarpetCell(2, 1, 2, 11, carpet="main")]


def test_hold_keeps_a_once_only_tag_present(rdm_pty: Rdm6300Device) -> None:
    with open_reader(f"rdm6300://{rdm_pty.url}?hold_ms=60000", DeviceContext(name="R1")) as held:
        rdm_pty.show(EM_TAG, frames=1)
        assert drain(held, rdm_pty, 1)
        again = held.scan(0.02)
        assert again is not None and again.uid == EM_TAG.uid
        assert held.stats.frames_ok == 1
    with open_reader(f"rdm6300://{rdm_pty.url}", DeviceContext(name="R2")) as fresh:
        rdm_pty.show(EM_TAG, frames=1)
        assert rdm_pty.wait_until(lambda s: s.frames_ok == 2)
        first = fresh.scan(1.0)
        assert first is not None and first.uid == EM_TAG.uid
        assert fresh.scan(0.02) is None
    with pytest.raises(ReaderSpecError, match=r"hold_ms -1\.0 must be >= 0"):
        open_reader("rdm6300:loop://?hold_ms=-1", DeviceContext(name="R3"))
