"""Reader specs: parsing, the driver registry, options, and sim:// readers fed by a source."""

from __future__ import annotations

import pytest

from roomsense.agents.readers import (
    FeigReader,
    Rdm6300Reader,
    ReaderDisconnected,
    ReaderError,
    ReaderSpec,
    ReaderSpecError,
    SimReader,
    known_drivers,
    open_reader,
    parse_spec,
)
from roomsense.agents.readers.registry import register_driver
from roomsense.agents.runtime.devices.reader import ReaderDriver
from roomsense.protocol.messages import CarpetCell, TagRead


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("rdm6300:///dev/ttyUSB0", ReaderSpec("rdm6300", "/dev/ttyUSB0")),
        ("rdm6300:/dev/ttyUSB0", ReaderSpec("rdm6300", "/dev/ttyUSB0")),
        ("rdm6300:COM3", ReaderSpec("rdm6300", "COM3")),
        ("rdm6300:loop://", ReaderSpec("rdm6300", "loop://")),
        ("rdm6300:socket://127.0.0.1:5000", ReaderSpec("rdm6300", "socket://127.0.0.1:5000")),
        ("feig:rfc2217://10.0.0.7:7000", ReaderSpec("feig", "rfc2217://10.0.0.7:7000")),
        (
            "feig:///dev/ttyUSB1?address=255&baud=38400",
            ReaderSpec("feig", "/dev/ttyUSB1", {"address": "255", "baud": "38400"}),
        ),
        (
            "rdm6300:socket://host:1?logging=debug&baud=9600",
            ReaderSpec("rdm6300", "socket://host:1?logging=debug", {"baud": "9600"}),
        ),
        ("sim://", ReaderSpec("sim", "")),
        ("RDM6300:loop://", ReaderSpec("rdm6300", "loop://")),
    ],
)
def test_spec_parsing(spec: str, expected: ReaderSpec) -> None:
    assert parse_spec(spec) == expected


def test_unknown_driver_lists_the_known_ones() -> None:
    with pytest.raises(ReaderSpecError, match=r"unknown reader driver 'acme' \(known: feig, rdm6300, sim\)"):
        parse_spec("acme:///dev/ttyUSB0")
    assert {"feig", "rdm6300", "sim"} <= set(known_drivers())


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("/dev/ttyUSB0", "is not '<driver>:<serial-url>'"),
        ("rdm6300", "is not '<driver>:<serial-url>'"),
        ("rdm6300:", "names no port"),
        ("rdm6300://dev/ttyUSB0", "neither a device path nor a URL"),
        (
            "rdm6300:///dev/ttyUSB0?adress=3",
            "unknown option 'adress' for driver 'rdm6300' \\(known: baud, hold_ms, lazy\\)",
        ),
        ("feig:///dev/ttyUSB0?address", "is not 'name=value"),
    ],
)
def test_bad_specs_say_what_is_wrong(spec: str, message: str) -> None:
    with pytest.raises(ReaderSpecError, match=message):
        parse_spec(spec)


def test_options_are_converted_and_keywords_override_the_query() -> None:
    reader = open_reader("feig:loop://?address=0x07&cache=no&gap_ms=12.5&baud=19200", reader_id="R1", retries=5)
    with reader:
        assert isinstance(reader, FeigReader)
        assert (reader.address, reader.cache, reader.gap, reader.retries, reader.baud) == (7, False, 0.0125, 5, 19200)
        assert reader.port.baudrate == 19200
    reader = open_reader("feig:loop://?address=7", reader_id="R1", address="9")
    with reader:
        assert isinstance(reader, FeigReader) and reader.address == 9


@pytest.mark.parametrize(
    ("spec", "options", "message"),
    [
        ("feig:loop://?address=seven", {}, "option address='seven' is not a valid int"),
        ("feig:loop://?cache=maybe", {}, "option cache='maybe' is not a valid bool"),
        ("rdm6300:loop://", {"address": 3}, "unknown option 'address' for driver 'rdm6300'"),
    ],
)
def test_bad_options_are_named(spec: str, options: dict, message: str) -> None:
    with pytest.raises(ReaderSpecError, match=message):
        open_reader(spec, reader_id="R1", **options)


def test_pyserial_rejects_unknown_url_options_as_a_spec_error() -> None:
    with pytest.raises(ReaderSpecError, match="R1: cannot open"):
        open_reader("rdm6300:loop://?colour=blue", reader_id="R1")


def test_errors_share_one_hierarchy() -> None:
    from roomsense.agents.errors import AgentError

    assert issubclass(ReaderSpecError, ReaderError) and issubclass(ReaderError, AgentError)
    assert issubclass(ReaderDisconnected, ReaderError)


def test_rdm6300_over_loop_is_opened_at_9600() -> None:
    with open_reader("rdm6300:loop://", reader_id="R1") as reader:
        assert isinstance(reader, Rdm6300Reader) and reader.port.baudrate == 9600
        assert repr(reader) == "<Rdm6300Reader R1 'loop://' open>"
    assert not reader.is_open


class _Reads:
    """A source like the carpet simulator's ``SimulatedObject.read`` bound to one reader."""

    def __init__(self, *reads: TagRead | None) -> None:
        self.reads = list(reads)

    def __call__(self) -> TagRead | None:
        return self.reads.pop(0)


def test_sim_reader_returns_what_the_source_reads() -> None:
    read = TagRead(reader="R3", time=1.0, cell=CarpetCell(1, 1, 2, 2))
    with open_reader("sim://", reader_id="R3", source=_Reads(read, None)) as reader:
        assert isinstance(reader, SimReader)
        assert reader.scan(0.1) == read
        assert reader.scan(0.1) is None
        assert (reader.stats.frames_ok, reader.stats.no_tag, reader.stats.scans) == (1, 1, 2)


def test_sim_reader_names_its_reads_and_maps_uids() -> None:
    source = _Reads(TagRead(reader="", time=2.0, uid="abc"))
    with open_reader("sim://", reader_id="R4", source=source, tag_map={"ABC": CarpetCell(3, 3, 1, 1)}) as reader:
        read = reader.scan(0.1)
    assert read is not None and read.reader == "R4" and read.cell == CarpetCell(3, 3, 1, 1)


def test_sim_reader_close_and_reopen() -> None:
    reader = open_reader("sim://", reader_id="R1", source=_Reads(None, None))
    reader.close()
    with pytest.raises(ReaderDisconnected, match="closed"):
        reader.scan(0.1)
    reader.reopen()
    assert reader.scan(0.1) is None and reader.stats.reconnects == 1


def test_sim_reader_needs_a_source() -> None:
    with pytest.raises(ReaderSpecError, match="needs a source"):
        open_reader("sim://", reader_id="R1")


def test_third_party_drivers_register_by_name() -> None:
    class EchoReader(Rdm6300Reader):
        driver_name = "echo-test"

    register_driver(EchoReader)
    with open_reader("echo-test:loop://", reader_id="R1") as reader:
        assert isinstance(reader, EchoReader)
    assert "echo-test" in known_drivers()

    class Bad(ReaderDriver):
        driver_name = "Bad Name"

        def _scan(self, port, timeout):  # type: ignore[no-untyped-def]
            return None

    with pytest.raises(ReaderSpecError, match="must be lower-case"):
        register_driver(Bad)
