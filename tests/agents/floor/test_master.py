"""The master driver over a real pty against the simulated master circuit, and over a TCP serial bridge."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from roomsense.agents.floor.errors import MasterDisconnected, MasterGarbled, MasterTimeout
from roomsense.agents.floor.master import MasterDriver
from roomsense.agents.floor.sim import FloorWorld, SimMaster, SimMasterDriver, floor_world
from roomsense.agents.runtime.devices import DeviceContext, DeviceScope, open_device
from roomsense.agents.runtime.devices.errors import FrameError, ReaderDisconnected, ReaderTimeout
from roomsense.agents.runtime.devices.transport import TcpTransport
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.floor.frame import ErrorCode, TileReading, encode_reply
from roomsense.protocol.floor.latency import LatencyModel
from roomsense.protocol.floor.tracker import OccupancyTracker

AMIRA, OMAR = "0A00B1C2D3", "0A00B1C2D4"
FAST = LatencyModel(baud=115200, t_reader_ms=1.0)
"""A fast line keeps these tests short; the timing itself is checked in test_model_timing.py."""


@pytest.fixture
def world() -> FloorWorld:
    floor = FloorWorld(6, 3)
    floor.place(AMIRA, 2)
    floor.place(OMAR, 5)
    return floor


def sim(world: FloorWorld, **options: float) -> SimMaster:
    settings = {"error_rate": 0.0, "pc_overhead_ms": 0.0, **options}
    return SimMaster(world, range(1, 7), model=FAST, seed=7, **settings)  # type: ignore[arg-type]


@pytest.fixture
def clean(world: FloorWorld) -> Iterator[tuple[SimMaster, MasterDriver]]:
    with sim(world) as master, MasterDriver(master.path, baud=115200, timeout_s=0.5) as driver:
        yield master, driver


def test_reads_tags_and_empty_tiles(clean: tuple[SimMaster, MasterDriver]) -> None:
    _, driver = clean
    readings = driver.scan(range(1, 7))  # type: ignore[arg-type]
    assert readings == [
        TileReading(1),
        TileReading(2, tag=AMIRA),
        TileReading(3),
        TileReading(4),
        TileReading(5, tag=OMAR),
        TileReading(6),
    ]
    assert driver.stats.tags == 2 and driver.stats.empty == 4


def test_a_tile_the_master_does_not_know_is_an_error_reading(clean: tuple[SimMaster, MasterDriver]) -> None:
    _, driver = clean
    assert driver.poll(9) == TileReading(9, error=ErrorCode.UNKNOWN_TILE)
    assert driver.stats.error_frames["UNKNOWN_TILE"] == 1


def test_silence_is_a_typed_timeout_and_the_next_poll_works(world: FloorWorld) -> None:
    with sim(world, silence_rate=1.0) as master, MasterDriver(master.path, baud=115200, timeout_s=0.02) as driver:
        with pytest.raises(MasterTimeout, match="tile 2: 0 of 13 bytes") as info:
            driver.poll(2)
        assert isinstance(info.value, ReaderTimeout)
        assert driver.poll_safe(3) == TileReading(3, error=ErrorCode.TIMEOUT)
        assert driver.stats.timeouts == 2
        master.silence_rate = 0.0
        driver.timeout_s = 0.5
        assert driver.poll(2) == TileReading(2, tag=AMIRA)


def test_garbled_frames_are_typed_counted_and_never_fatal(world: FloorWorld) -> None:
    with sim(world, garble_rate=1.0) as master, MasterDriver(master.path, baud=115200, timeout_s=0.5) as driver:
        with pytest.raises(MasterGarbled) as info:
            for _ in range(20):  # a flipped case bit of a hex letter can still decode to the same tag
                driver.poll(2)
        assert isinstance(info.value, FrameError)
        assert info.value.master == "master" and info.value.tile == 2 and len(info.value.data) == 13
        readings = driver.scan([1, 2, 3, 4, 5, 6])
        assert len(readings) == 6
        assert all(r.error == ErrorCode.GARBLED or r.tag in (None, AMIRA, OMAR) for r in readings)
        assert driver.stats.garbled >= 1
        master.garble_rate = 0.0
        assert driver.poll(5) == TileReading(5, tag=OMAR)


def test_a_missing_device_is_a_typed_disconnect(tmp_path: Path) -> None:
    with pytest.raises(MasterDisconnected, match="master m9: cannot open") as info:
        MasterDriver(str(tmp_path / "no-such-tty"), master_id="m9")
    assert isinstance(info.value, ReaderDisconnected)
    driver = MasterDriver(str(tmp_path / "no-such-tty"), master_id="m9", lazy=True)
    with pytest.raises(MasterDisconnected, match="master m9: cannot open"):
        driver.open()
    assert driver.poll_safe(1) == TileReading(1, error=ErrorCode.DISCONNECTED)
    assert driver.stats.disconnects == 1


def test_stable_symlink_names_the_device(world: FloorWorld, tmp_path: Path) -> None:
    link = tmp_path / "floor-m1"
    with sim(world, link=link) as master:  # type: ignore[arg-type]
        assert master.path == str(link) and link.is_symlink()
        with MasterDriver(str(link), baud=115200, timeout_s=0.5) as driver:
            assert driver.poll(2).tag == AMIRA
    assert not link.exists()


def test_with_the_papers_wireless_error_rate_no_error_frame_becomes_a_player(world: FloorWorld) -> None:
    players = {AMIRA: "amira", OMAR: "omar"}
    tracker = OccupancyTracker(players.get, leave_after=3, decode_time_s=0.0)
    with sim(world, error_rate=0.1108) as master, MasterDriver(master.path, baud=115200, timeout_s=0.5) as driver:
        for k in range(120):
            readings = driver.scan([1, 2, 3, 4, 5, 6])
            for transition in tracker.update(readings, now=k * 0.01):
                assert (transition.tag, transition.tile) in {(AMIRA, 2), (OMAR, 5)}
                assert transition.kind == "entered"
        stats = driver.stats
    errors = stats.error_frames["NO_ACK"]
    ratio = errors / stats.polls
    print(f"\nwireless error frames: {errors}/{stats.polls} = {ratio:.2%} (paper: 11.08 %)")
    # A frame that arrives after the poll timed out (a loaded machine) is drained, not counted.
    assert errors <= master.stats.wireless_errors <= errors + stats.timeouts + stats.garbled
    assert 0.07 < ratio < 0.15
    assert tracker.occupancy() == [(2, "amira", AMIRA), (5, "omar", OMAR)]
    assert tracker.stats.errors == stats.failures


def test_unplugging_the_master_is_a_typed_disconnect_and_replugging_works(world: FloorWorld) -> None:
    with sim(world) as master, MasterDriver(master.path, baud=115200, timeout_s=0.5) as driver:
        assert driver.poll(2).tag == AMIRA
        master.stop()
        assert driver.poll_safe(2).error in (ErrorCode.DISCONNECTED, ErrorCode.TIMEOUT)
        with pytest.raises(MasterDisconnected):
            driver.close()
            driver.open()
        master.start()
        driver.open()
        assert driver.poll(5).tag == OMAR
        assert driver.stats.disconnects >= 1


FLOOR = parse_deployment("""
site = "s"
room = "r"
[[floors]]
id = "f"
tiles = 6
columns = 3
w = 14
baud = 115200
t_reader_ms = 1.0
timeout_ms = 400.0
sim = { error_rate = 0.0, pc_overhead_ms = 0.0 }
[[floors.masters]]
id = "m1"
spec = "sim://"
tiles = [1, 2, 3, 4, 5, 6]
baud = 115200
""").floors[0]


def test_a_master_spec_opens_the_driver_with_its_floors_line_settings(world: FloorWorld) -> None:
    master = FLOOR.masters[0]
    context = DeviceContext(name="m1", owner=FLOOR, config=master, scope=DeviceScope())
    with sim(world) as device:
        driver = open_device("master", f"master://{device.path}?baud=230400", context)
        assert isinstance(driver, MasterDriver) and driver.is_open
        assert (driver.master_id, driver.baud, driver.w, driver.timeout_s) == ("m1", 230400, 14, 0.4)
        driver.close()
        assert not driver.is_open


def test_sim_masters_of_a_floor_share_the_world_in_their_scope(world: FloorWorld) -> None:
    scope = DeviceScope()
    assert floor_world(scope, FLOOR, world) is world
    context = DeviceContext(name="m1", owner=FLOOR, config=FLOOR.masters[0], scope=scope)
    driver = open_device("master", "sim://", context)
    try:
        assert isinstance(driver, SimMasterDriver) and driver.device.world is world
        assert driver.scan([2, 5]) == [TileReading(2, tag=AMIRA), TileReading(5, tag=OMAR)]
    finally:
        driver.close()
    assert not Path(driver.device.path).exists()


class TcpMaster(threading.Thread):
    """A master circuit behind a TCP serial bridge: every tile answers with one tag."""

    def __init__(self, tag: str) -> None:
        super().__init__(daemon=True)
        self.tag = tag
        self.transport = TcpTransport()
        self.transport.open()
        self.stopping = threading.Event()

    def run(self) -> None:
        while not self.stopping.is_set():
            for tile in self.transport.poll(0.01):
                self.transport.send(encode_reply(TileReading(tile, tag=self.tag)))

    def close(self) -> None:
        self.stopping.set()
        self.join(5)
        self.transport.close()


def test_a_master_behind_a_tcp_serial_bridge() -> None:
    bridge = TcpMaster(AMIRA)
    bridge.start()
    try:
        driver = open_device("master", f"master:{bridge.transport.url}?baud=38400", DeviceContext(name="m2"))
        try:
            assert (driver.baud, driver.w) == (38400, 13)
            assert driver.scan([3, 4]) == [TileReading(3, tag=AMIRA), TileReading(4, tag=AMIRA)]
        finally:
            driver.close()
    finally:
        bridge.close()
