"""The FEIG ISO 15693 driver against its simulated reader over a pty and socket://, and on loop://."""

from __future__ import annotations

from pathlib import Path

import pytest

from roomsense.agents.readers.feig import FeigReader
from roomsense.agents.readers.simdevice import FeigDevice, SimTag
from roomsense.agents.runtime.devices import (
    DeviceContext,
    ReaderCommandError,
    ReaderDisconnected,
    ReaderSpecError,
    ReaderTimeout,
    open_reader,
)
from roomsense.agents.runtime.devices.transport import PtyTransport
from roomsense.protocol.messages import CarpetCell

ISO_TAG = SimTag("E007000012345678", CarpetCell(2, 1, 2, 11))
ISO_OTHER = SimTag("E0040150ABCDEF01", CarpetCell(5, 3, 7, 1))
BLANK = SimTag("E0040150ABCDEF02")


def spec(device: FeigDevice) -> str:
    """The device's spec; on a pty with parity N (see the driver's docstring)."""
    return f"feig:{device.url}" if "://" in device.url else f"feig://{device.url}?parity=N"


def feig(device: FeigDevice, **options) -> FeigReader:
    """A driver on ``device``; a generous inter-byte gap keeps a loaded machine from splitting answers."""
    options.setdefault("gap_ms", 100.0)
    reader = open_reader(spec(device), DeviceContext(name="R1", carpet="main"), **options)
    assert isinstance(reader, FeigReader)
    return reader


@pytest.fixture(params=["pty", "tcp"])
def device(request: pytest.FixtureRequest) -> FeigDevice:
    return request.getfixturevalue(f"feig_{request.param}")


def test_reads_cell_from_tag_memory(device: FeigDevice) -> None:
    device.show(ISO_TAG)
    with feig(device) as reader:
        read = reader.scan(1.0)
    assert read is not None
    assert (read.reader, read.uid, read.cell) == ("R1", ISO_TAG.uid, CarpetCell(2, 1, 2, 11, carpet="main"))
    assert device.sent.requests == 2
    assert reader.stats.frames_ok == 2


def test_empty_field_is_none(device: FeigDevice) -> None:
    with feig(device) as reader:
        assert reader.scan(1.0) is None
        assert reader.stats.no_tag == 1 and reader.stats.timeouts == 0


def test_cells_are_cached_per_uid(device: FeigDevice) -> None:
    device.show(ISO_TAG)
    with feig(device) as reader:
        first, second = reader.scan(1.0), reader.scan(1.0)
    assert first is not None and second is not None and first.cell == second.cell
    assert device.sent.requests == 3


def test_cache_off_reads_memory_every_scan(device: FeigDevice) -> None:
    device.show(ISO_TAG)
    with feig(device, cache=False) as reader:
        reader.scan(1.0)
        reader.scan(1.0)
    assert device.sent.requests == 4


def test_blank_tag_falls_back_to_the_tag_map(device: FeigDevice) -> None:
    device.show(BLANK)
    with open_reader(spec(device), DeviceContext(name="R1", tag_map={BLANK.uid: CarpetCell(4, 4, 4, 4)})) as reader:
        read = reader.scan(1.0)
    assert read is not None and read.cell == CarpetCell(4, 4, 4, 4)


def test_several_tags_in_the_field_read_the_first(device: FeigDevice) -> None:
    device.show_many([ISO_OTHER, ISO_TAG])
    with feig(device) as reader:
        read = reader.scan(1.0)
    assert read is not None and read.uid == ISO_OTHER.uid and read.cell is not None and read.cell.m == 5


@pytest.mark.parametrize("fault", ["checksum", "truncated", "garbage"])
def test_a_corrupted_answer_is_counted_and_the_read_still_arrives(device: FeigDevice, fault: str) -> None:
    device.show(ISO_TAG)
    device.inject(fault)  # type: ignore[arg-type]
    with feig(device) as reader:
        read = reader.scan(2.0)
        stats = reader.stats
    assert read is not None and read.cell == CarpetCell(2, 1, 2, 11, carpet="main")
    sent = device.sent
    assert (stats.bad_checksum, stats.truncated, stats.garbage_bytes) == (
        sent.bad_checksum,
        sent.truncated,
        sent.garbage_bytes,
    )
    assert stats.frames_ok == sent.frames_ok == 2
    assert stats.bad_frames + stats.garbage_bytes > 0


def test_every_scan_reads_while_faults_keep_coming(device: FeigDevice) -> None:
    device.show(ISO_TAG)
    faults = ["checksum", "garbage", "truncated"] * 4
    device.inject(*faults)  # type: ignore[arg-type]
    with feig(device, cache=False) as reader:
        reads = [reader.scan(2.0) for _ in range(8)]
        stats = reader.stats
    assert all(r is not None and r.uid == ISO_TAG.uid for r in reads)
    assert (stats.bad_checksum, stats.truncated, stats.garbage_bytes) == (
        device.sent.bad_checksum,
        device.sent.truncated,
        device.sent.garbage_bytes,
    )
    assert stats.bad_checksum == 4 and stats.truncated == 4


def test_silent_reader_times_out(device: FeigDevice) -> None:
    device.silent = True
    with feig(device) as reader:
        with pytest.raises(ReaderTimeout, match="no answer"):
            reader.scan(0.1)
        assert reader.stats.timeouts == 1
        device.silent = False
        device.show(ISO_TAG)
        assert reader.scan(1.0) is not None


def test_bus_address_is_respected(feig_pty: FeigDevice) -> None:
    feig_pty.address = 3
    feig_pty.show(ISO_TAG)
    with feig(feig_pty, address=3) as reader:
        assert reader.scan(1.0) is not None
    with feig(feig_pty, address=4) as reader, pytest.raises(ReaderTimeout):
        reader.scan(0.1)


def test_loop_url_echo_is_recognised_not_taken_for_an_answer() -> None:
    with open_reader("feig:loop://", DeviceContext(name="R1")) as reader:
        with pytest.raises(ReaderTimeout):
            reader.scan(0.1)
        assert reader.stats.echoes >= 1 and reader.stats.no_tag == 0


def test_pty_device_gone_then_back_at_the_same_path(tmp_path: Path) -> None:
    device = FeigDevice(PtyTransport(tmp_path / "R2"))
    device.start()
    device.show(ISO_TAG)
    reader = open_reader(spec(device), DeviceContext(name="R1"))
    try:
        assert reader.scan(1.0) is not None
        device.stop()
        with pytest.raises(ReaderDisconnected):
            reader.scan(0.2)
        with pytest.raises(ReaderDisconnected):
            reader.reopen()
        device.start()
        reader.reopen()
        read = reader.scan(1.0)
        assert read is not None and read.uid == ISO_TAG.uid
        assert reader.stats.reconnects == 1 and reader.stats.disconnects == 1
    finally:
        reader.close()
        device.stop()


def test_socket_device_gone_then_back_on_the_same_port(feig_tcp: FeigDevice) -> None:
    feig_tcp.show(ISO_TAG)
    reader = feig(feig_tcp)
    try:
        assert reader.scan(1.0) is not None
        feig_tcp.stop()
        with pytest.raises((ReaderDisconnected, ReaderTimeout)):
            for _ in range(20):
                reader.scan(0.05)
        feig_tcp.start()
        reader.reopen()
        assert reader.scan(1.0) is not None
    finally:
        reader.close()


def test_bad_options_are_named() -> None:

    with pytest.raises(ReaderSpecError, match="address 300"):
        open_reader("feig:loop://?address=300", DeviceContext(name="R1"))
    with pytest.raises(ReaderSpecError, match="parity 'X'"):
        open_reader("feig:loop://", DeviceContext(name="R1"), parity="X")


class _ScriptedReader:
    """A TCP peer answering each request with the next canned response (frames with good CRCs)."""

    def __init__(self, responses: list[bytes]) -> None:
        import socket
        import threading

        self.responses = responses
        self.server = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        from roomsense.protocol.frames.feig import FeigFrame, FeigFrameParser

        client, _ = self.server.accept()
        parser = FeigFrameParser()
        with client:
            while self.responses:
                data = client.recv(256)
                if not data:
                    return
                for item in parser.feed(data):
                    if isinstance(item, FeigFrame) and self.responses:
                        client.sendall(self.responses.pop(0))
            client.recv(256)

    def close(self) -> None:
        self.server.close()
        self.thread.join(2.0)


def test_frames_with_a_good_crc_but_nonsense_content_are_counted_as_malformed() -> None:
    from roomsense.protocol.frames import feig_iso as iso
    from roomsense.protocol.frames.feig import encode_frame

    uid = bytes.fromhex(ISO_TAG.uid)
    peer = _ScriptedReader(
        [
            encode_frame(0, iso.CMD_ISO_HOST, bytes([0x00, 0x02, 0x03, 0x00]) + uid),
            iso.inventory_response(0, [iso.InventoryRecord(uid)]),
            encode_frame(0, iso.CMD_ISO_HOST, bytes([0x00, 0x01, 0x04, 0x00, 2, 0, 2, 11])),
        ]
    )
    try:
        with open_reader(
            f"feig:{peer.url}", DeviceContext(name="R1", tag_map={ISO_TAG.uid: CarpetCell(9, 9, 9, 9)})
        ) as reader:
            assert reader.scan(1.0) is None
            assert reader.stats.malformed == 1
            read = reader.scan(1.0)
            assert read is not None and read.uid == ISO_TAG.uid and read.cell == CarpetCell(9, 9, 9, 9)
            assert reader.stats.malformed == 2
    finally:
        peer.close()


def test_bad_frames_are_logged(feig_tcp: FeigDevice, caplog: pytest.LogCaptureFixture) -> None:
    import logging

    feig_tcp.show(ISO_TAG)
    feig_tcp.inject("checksum")
    with caplog.at_level(logging.DEBUG, logger="roomsense.readers"), feig(feig_tcp) as reader:
        assert reader.scan(2.0) is not None
    messages = [record.getMessage() for record in caplog.records if record.name == "roomsense.readers"]
    assert any("skipped checksum frame" in message for message in messages)
    assert any("1 bad checksum" in message for message in messages)


def test_programming_a_blank_tag_then_reading_its_cell(device: FeigDevice) -> None:

    device.show(BLANK)
    with feig(device) as reader:
        first = reader.scan(1.0)
        assert first is not None and first.cell is None
        reader.write_cell(BLANK.uid, CarpetCell(3, 2, 5, 7))
        read = reader.scan(1.0)
        assert read is not None and read.cell == CarpetCell(3, 2, 5, 7, carpet="main")
        assert device.written[BLANK.uid] == {0: bytes([3, 2, 5, 7])}
        with pytest.raises(ReaderCommandError, match=r"writing tag E007000012345678: .*STATUS 0x01"):
            reader.write_cell(ISO_TAG.uid, CarpetCell(1, 1, 1, 1))
        with pytest.raises(ReaderCommandError, match=r"1\.\.255"):
            reader.write_cell(BLANK.uid, CarpetCell(0, 1, 1, 1))
