"""The one device grammar and its registry: specs, kinds, entry points, registered drivers, the device scope."""

from __future__ import annotations

import copy
import threading
import tomllib
from collections.abc import Iterator
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import pytest
import serial

from roomsense.agents.readers.feig import FeigReader
from roomsense.agents.readers.rdm6300 import Rdm6300Reader
from roomsense.agents.runtime.devices import (
    KINDS,
    DeviceContext,
    DeviceScope,
    DeviceSpec,
    ReaderDisconnected,
    ReaderDriver,
    ReaderError,
    ReaderSpecError,
    driver_class,
    known_drivers,
    open_device,
    open_reader,
    parse_spec,
    register_driver,
)
from roomsense.agents.runtime.devices import registry as registry_module
from roomsense.agents.runtime.errors import AgentError
from roomsense.agents.sim.devices import SimCarpetReader
from roomsense.protocol.messages import TagRead

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def registry() -> Iterator[None]:
    """Drivers a test registers are gone after it: the registry's tables are restored."""
    tables = registry_module._registry._drivers
    saved = copy.copy({kind: dict(table) for kind, table in tables.items()})
    yield
    for kind, table in saved.items():
        tables[kind].clear()
        tables[kind].update(table)


class RecordingDriver:
    """A driver of any kind that keeps what it was opened with (a device with no port at all)."""

    needs_port: ClassVar[bool] = False
    option_types: ClassVar[dict[str, type]] = {"speed": float}

    def __init__(self, spec: DeviceSpec, context: DeviceContext, options: dict[str, Any]) -> None:
        self.spec = spec
        self.context = context
        self.options = options

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: DeviceContext, **options: Any) -> RecordingDriver:
        return cls(spec, context, options)


# ---------------------------------------------------------------- the grammar


@pytest.mark.parametrize(
    ("spec", "driver", "url", "options"),
    [
        ("rdm6300:///dev/ttyUSB0", "rdm6300", "/dev/ttyUSB0", {}),
        ("rdm6300:/dev/ttyUSB0", "rdm6300", "/dev/ttyUSB0", {}),
        ("rdm6300:COM3", "rdm6300", "COM3", {}),
        ("rdm6300:loop://", "rdm6300", "loop://", {}),
        ("rdm6300:socket://127.0.0.1:5000", "rdm6300", "socket://127.0.0.1:5000", {}),
        ("feig:rfc2217://10.0.0.7:7000", "feig", "rfc2217://10.0.0.7:7000", {}),
        ("feig:///dev/ttyUSB1?address=255&baud=38400", "feig", "/dev/ttyUSB1", {"address": "255", "baud": "38400"}),
        (
            "rdm6300:socket://host:1?logging=debug&baud=9600",
            "rdm6300",
            "socket://host:1?logging=debug",
            {"baud": "9600"},
        ),
        ("sim://", "sim", "", {}),
        ("RDM6300:loop://", "rdm6300", "loop://", {}),
    ],
)
def test_reader_specs_split_into_driver_url_and_options(
    spec: str, driver: str, url: str, options: dict[str, str]
) -> None:
    assert parse_spec(spec) == DeviceSpec("reader", driver, url, options, spec)


def test_unknown_driver_lists_the_known_ones() -> None:
    with pytest.raises(ReaderSpecError, match=r"unknown reader driver 'acme' \(known: feig, rdm6300, sim\)"):
        parse_spec("acme:///dev/ttyUSB0")


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("/dev/ttyUSB0", "is not '<driver>:<serial-url>' \\(e.g. 'rdm6300:///dev/ttyUSB0'\\)"),
        ("rdm6300", "is not '<driver>:<serial-url>'"),
        ("R1=rdm6300:///dev/ttyUSB0", "unknown reader driver 'r1=rdm6300'"),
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
    reader = open_reader(
        "feig:loop://?address=0x07&cache=no&gap_ms=12.5&baud=19200", DeviceContext(name="R1"), retries=5
    )
    with reader:
        assert isinstance(reader, FeigReader)
        assert (reader.address, reader.cache, reader.gap, reader.retries, reader.baud) == (7, False, 0.0125, 5, 19200)
        assert reader.port.baudrate == 19200
    reader = open_reader("feig:loop://?address=7", DeviceContext(name="R1"), address="9")
    with reader:
        assert isinstance(reader, FeigReader) and reader.address == 9


@pytest.mark.parametrize(
    ("spec", "options", "message"),
    [
        ("feig:loop://?address=seven", {}, "option address='seven' is not a valid int"),
        ("feig:loop://?cache=maybe", {}, "option cache='maybe' is not a valid bool"),
        ("rdm6300:loop://", {"address": 3}, "R1: unknown option 'address' for reader driver 'rdm6300'"),
    ],
)
def test_bad_options_are_named(spec: str, options: dict[str, Any], message: str) -> None:
    with pytest.raises(ReaderSpecError, match=message):
        open_reader(spec, DeviceContext(name="R1"), **options)


def test_pyserial_rejects_unknown_url_options_as_a_spec_error() -> None:
    with pytest.raises(ReaderSpecError, match="R1: cannot open"):
        open_reader("rdm6300:loop://?colour=blue", DeviceContext(name="R1"))


def test_errors_share_one_hierarchy() -> None:
    assert issubclass(ReaderSpecError, ReaderError) and issubclass(ReaderError, AgentError)
    assert issubclass(ReaderSpecError, ValueError), "a bad spec is also a bad value"
    assert issubclass(ReaderDisconnected, ReaderError)


def test_rdm6300_over_loop_is_opened_at_9600() -> None:
    with open_reader("rdm6300:loop://", DeviceContext(name="R1")) as reader:
        assert isinstance(reader, Rdm6300Reader) and reader.port.baudrate == 9600
        assert repr(reader) == "<Rdm6300Reader R1 'loop://' open>"
    assert not reader.is_open


# ---------------------------------------------------------------- kinds and entry points


def test_each_kind_has_its_own_drivers_and_examples() -> None:
    assert KINDS == ("reader", "master", "terminal")
    with pytest.raises(ReaderSpecError, match=r"master spec '/dev/ttyUSB0' .*\(e\.g\. 'master:///dev/ttyUSB0'\)"):
        parse_spec("/dev/ttyUSB0", "master")
    with pytest.raises(ReaderSpecError, match=r"terminal spec 'nothing' .*\(e\.g\. 'sim://'\)"):
        parse_spec("nothing", "terminal")
    with pytest.raises(ReaderSpecError, match="unknown device kind 'antenna'"):
        known_drivers("antenna")  # type: ignore[arg-type]
    with pytest.raises(ReaderSpecError, match="unknown master driver 'feig'"):
        parse_spec("feig:///dev/ttyUSB0", "master")


def test_entry_points_of_the_distribution_are_the_registry_drivers() -> None:
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    for kind in KINDS:
        group = f"roomsense.{kind}s"
        names = {entry.name for entry in entry_points(group=group)}
        assert names == set(declared[group]), f"the installed {group} are the ones pyproject.toml declares"
        assert names <= set(known_drivers(kind))
        for name in names:
            assert callable(getattr(driver_class(kind, name), "from_spec", None)), f"{kind} driver {name}"
    assert driver_class("reader", "rdm6300") is Rdm6300Reader
    assert driver_class("reader", "feig") is FeigReader
    assert driver_class("reader", "sim") is SimCarpetReader
    for name in ("rdm6300", "feig", "sim"):
        cls = driver_class("reader", name)
        assert issubclass(cls, ReaderDriver) and cls.driver_name == name


def test_a_terminal_can_use_every_reader_driver() -> None:
    assert {"rdm6300", "feig", "sim"} <= set(known_drivers("terminal"))
    assert driver_class("terminal", "rdm6300") is Rdm6300Reader
    assert driver_class("terminal", "feig") is FeigReader
    assert driver_class("terminal", "sim") is not SimCarpetReader, "a kind's own driver comes first"
    assert parse_spec("rdm6300:loop://", "terminal") == DeviceSpec(
        "terminal", "rdm6300", "loop://", {}, "rdm6300:loop://"
    )
    with open_device("terminal", "rdm6300:loop://", DeviceContext(name="T1")) as reader:
        assert isinstance(reader, Rdm6300Reader) and reader.reader_id == "T1"


# ---------------------------------------------------------------- registering drivers


@pytest.mark.usefixtures("registry")
def test_registered_classes_are_opened_with_the_spec_context_and_options() -> None:
    register_driver("master", "recording", RecordingDriver)
    assert "recording" in known_drivers("master") and "recording" not in known_drivers("reader")
    context = DeviceContext(name="M1", owner="floor-1", config={"tiles": 12})
    device = open_device("master", "recording://?speed=2.5&baud=38400", context)
    assert isinstance(device, RecordingDriver)
    assert device.spec == DeviceSpec("master", "recording", "", {"speed": "2.5", "baud": "38400"}, device.spec.text)
    assert device.context is context
    assert device.options == {"speed": 2.5, "baud": 38400}, "options arrive as the types the driver declares"


@pytest.mark.usefixtures("registry")
def test_a_module_path_is_loaded_on_first_use() -> None:
    register_driver("reader", "lazy-echo", "roomsense.agents.readers.rdm6300:Rdm6300Reader")
    assert driver_class("reader", "lazy-echo") is Rdm6300Reader
    register_driver("reader", "missing", "roomsense.agents.readers.nothing:Reader")
    with pytest.raises(ReaderSpecError, match=r"reader driver 'missing' \(roomsense.agents.readers.nothing:Reader\)"):
        parse_spec("missing:loop://")


@pytest.mark.usefixtures("registry")
def test_a_subclass_of_a_driver_registers_by_name() -> None:
    class EchoReader(Rdm6300Reader):
        driver_name = "echo-test"

    register_driver("reader", "echo-test", EchoReader)
    with open_reader("echo-test:loop://", DeviceContext(name="R1")) as reader:
        assert isinstance(reader, EchoReader)
    assert "echo-test" in known_drivers("reader")
    with pytest.raises(ReaderSpecError, match="must be lower-case"):
        register_driver("reader", "Bad Name", EchoReader)


@pytest.mark.usefixtures("registry")
def test_only_drivers_without_a_port_take_an_empty_url() -> None:
    class Needy(ReaderDriver):
        def _scan(self, port: serial.SerialBase, timeout: float) -> TagRead | None:
            return None

    register_driver("reader", "needy", Needy)
    register_driver("reader", "portless", RecordingDriver)
    with pytest.raises(ReaderSpecError, match="names no port"):
        parse_spec("needy://")
    assert parse_spec("portless://").url == ""


# ---------------------------------------------------------------- the scope devices share


class Closable:
    def __init__(self, name: str, closed: list[str]) -> None:
        self.name = name
        self._closed = closed

    def close(self) -> None:
        self._closed.append(self.name)


def test_a_scope_makes_each_shared_value_once() -> None:
    scope = DeviceScope()
    made: list[str] = []

    def make(name: str) -> str:
        made.append(name)
        return name.upper()

    assert scope.shared("world", lambda: make("world")) == "WORLD"
    assert scope.shared("world", lambda: make("again")) == "WORLD"
    assert scope.shared(("bus", 2), lambda: make("bus")) == "BUS"
    assert made == ["world", "bus"] and scope.values() == ["WORLD", "BUS"]


def test_threads_sharing_a_value_get_the_same_one() -> None:
    scope = DeviceScope()
    made: list[object] = []
    results: list[object] = []
    start = threading.Barrier(8)

    def make() -> object:
        value = object()
        made.append(value)
        return value

    def use() -> None:
        start.wait()
        results.append(scope.shared("world", make))

    threads = [threading.Thread(target=use) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(made) == 1 and results == made * 8


def test_closing_a_scope_closes_its_values_last_made_first() -> None:
    scope = DeviceScope()
    closed: list[str] = []
    scope.shared("a", lambda: Closable("a", closed))
    scope.shared("plain", lambda: 42)
    scope.shared("b", lambda: Closable("b", closed))
    scope.close()
    assert closed == ["b", "a"] and scope.values() == []
    fresh = scope.shared("a", lambda: Closable("a2", closed))
    assert fresh.name == "a2", "after close a scope makes values anew"


def test_devices_opened_in_one_context_scope_share_it() -> None:
    scope = DeviceScope()
    first = open_device("reader", "rdm6300:loop://", DeviceContext(name="R1", scope=scope))
    second = open_device("reader", "rdm6300:loop://", DeviceContext(name="R2", scope=scope))
    with first, second:
        assert (first.reader_id, second.reader_id) == ("R1", "R2")
    assert DeviceContext().scope is not DeviceContext().scope, "each context without one gets a scope of its own"
