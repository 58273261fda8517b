"""The floor agent over a real Zenoh router, a real pty-simulated master and a real SQLite registry."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path

import msgspec
import pytest
import zenoh

from roomsense.agents.floor.agent import FloorAgent, find_floor
from roomsense.agents.floor.errors import FloorError
from roomsense.agents.floor.sim import FloorWorld, SimMasterDriver, floor_world
from roomsense.agents.runtime import open_session
from roomsense.agents.runtime.devices import DeviceScope, ReaderSpecError, open_device
from roomsense.protocol.deployment import Deployment, parse_deployment
from roomsense.protocol.messages import FloorEvent, Occupancy, PlayerEntered, PlayerLeft

from ...support.waiting import wait_for
from .floorkit import AMIRA, OMAR, Collector, fast_floor_text, running_floor


def test_each_step_is_exactly_one_left_and_one_entered(
    fast_floor: Callable[..., Deployment], zenoh_client: zenoh.Session
) -> None:
    deployment = fast_floor()
    floor = find_floor(deployment, "f1")
    keys = deployment.keys
    events = Collector(FloorEvent)
    snapshots = Collector(Occupancy)
    world = FloorWorld(floor.tiles, floor.columns)
    with (
        zenoh_client.declare_subscriber(keys.floor_events("*"), events),
        zenoh_client.declare_subscriber(keys.floor_occupancy("f1"), snapshots),
        running_floor(deployment, world) as agent,
    ):
        wait_for(lambda: len(snapshots.snapshot()) >= 3, what="occupancy snapshots")
        path = [1, 2, 3, 6, 5]
        for step, tile in enumerate(path):
            world.place(AMIRA, tile)
            wait_for(lambda n=2 * step + 1: len(events.snapshot()) >= n, what=f"step to tile {tile}")
            # stay a few cycles (with the paper's 11 % errors) before the next step
            cycles = agent.stats.cycles
            wait_for(lambda c=cycles: agent.stats.cycles >= c + 8, what="cycles on the tile")
        world.place(AMIRA, None)
        wait_for(lambda: len(events.snapshot()) >= 2 * len(path), what="leaving the floor")
        wait_for(lambda c=agent.stats.cycles: agent.stats.cycles >= c + 10, what="quiet cycles")
        occupancy = agent.last_occupancy
        stats = agent.stats
        error_readings = stats.error_readings

    got = [(type(e).__name__, e.object, e.tile, e.tag) for e in events.snapshot()]
    expected = [("PlayerEntered", "amira", 1, AMIRA)]
    for before, after in itertools.pairwise(path):
        expected += [("PlayerLeft", "amira", before, AMIRA), ("PlayerEntered", "amira", after, AMIRA)]
    expected.append(("PlayerLeft", "amira", path[-1], AMIRA))
    assert got == expected
    seqs = [e.seq for e in events.snapshot()]
    assert seqs == list(range(agent.seq_base + 1, agent.seq_base + len(expected) + 1))
    assert all(e.hlc and e.floor == "f1" for e in events.snapshot())
    assert set(events.keys) == {"school/test/floor/f1/events"}
    assert {enc.split(";")[1] for enc in events.encodings} == {"roomsense/player-entered", "roomsense/player-left"}
    assert error_readings > 0, "the simulated master injected no wireless errors"
    print(f"\nerror readings: {error_readings}/{stats.readings} = {error_readings / stats.readings:.1%}")
    assert occupancy is not None and occupancy.tiles == ()
    assert any(s.tiles and s.tiles[0].player == "amira" for s in snapshots.snapshot())
    assert all(s.cycle_ms > 0 and s.floor == "f1" for s in snapshots.snapshot())


def test_two_children_and_an_unregistered_tag(
    fast_floor: Callable[..., Deployment], zenoh_client: zenoh.Session
) -> None:
    deployment = fast_floor(error_rate=0.0)
    floor = find_floor(deployment)
    events = Collector(FloorEvent)
    world = FloorWorld(floor.tiles, floor.columns)
    world.place(AMIRA, 2)
    world.place(OMAR, 4)
    world.place("00000000FF", 6)
    with (
        zenoh_client.declare_subscriber(deployment.keys.floor_events("f1"), events),
        running_floor(deployment, world),
    ):
        wait_for(lambda: len(events.snapshot()) >= 3, what="three players")
        replies = list(zenoh_client.get(deployment.keys.floor("*", "state"), timeout=5.0))
        while_running = events.snapshot()
        players = {(e.object, e.tile) for e in while_running if isinstance(e, PlayerEntered)}
        assert players == {("amira", 2), ("omar", 4), ("tag-00000000FF", 6)}
        assert not [e for e in while_running if isinstance(e, PlayerLeft)]
    # A clean stop: everyone leaves the floor then, so no tile counts the time the floor is off.
    wait_for(lambda: len(events.snapshot()) >= 6, what="everyone leaving at the stop")
    assert {(e.object, e.tile) for e in events.snapshot() if isinstance(e, PlayerLeft)} == players
    (reply,) = replies
    assert str(reply.ok.key_expr) == "school/test/floor/f1/state"
    state = reply.ok.payload.to_string()
    assert '"floor":"f1"' in state and '"masters":{"m1"' in state


def test_simulated_children_walk_by_themselves(
    fast_floor: Callable[..., Deployment], zenoh_client: zenoh.Session
) -> None:
    """Without a world in their scope, ``sim://`` masters share one where the deployment's students walk."""
    deployment = fast_floor()
    floor = find_floor(deployment)
    events = Collector(FloorEvent)
    with (
        zenoh_client.declare_subscriber(deployment.keys.floor_events("f1"), events),
        running_floor(deployment) as agent,
    ):
        wait_for(lambda: len(events.snapshot()) >= 4, timeout=20, what="the children's steps")
        positions = floor_world(agent.scope, floor).positions()
    assert set(positions) <= {AMIRA, OMAR}
    by_player: dict[str, list[FloorEvent]] = {}
    for event in events.snapshot():
        by_player.setdefault(event.object, []).append(event)
    assert set(by_player) <= {"amira", "omar"}
    for player_events in by_player.values():
        kinds = [type(e).__name__ for e in player_events]
        assert kinds[0] == "PlayerEntered"
        assert all(a != b for a, b in itertools.pairwise(kinds))  # entered and left alternate


def test_an_unplugged_master_makes_no_player_leave(
    fast_floor: Callable[..., Deployment], zenoh_client: zenoh.Session
) -> None:
    """While the master is gone its tiles read as errors; plugged back in, the agent reopens it and goes on."""
    deployment = fast_floor(error_rate=0.0)
    floor = find_floor(deployment)
    events = Collector(FloorEvent)
    world = FloorWorld(floor.tiles, floor.columns)
    world.place(AMIRA, 3)
    with (
        zenoh_client.declare_subscriber(deployment.keys.floor_events("f1"), events),
        running_floor(deployment, world) as agent,
    ):
        wait_for(lambda: len(events.snapshot()) == 1, what="amira on tile 3")
        (driver,) = agent.masters.values()
        assert isinstance(driver, SimMasterDriver)
        simulated = driver.device
        simulated.stop()
        wait_for(lambda: agent.master_stats()["m1"].disconnects >= 1, what="the agent seeing the unplug")
        cycles = agent.stats.cycles
        wait_for(lambda: agent.stats.cycles >= cycles + 10, what="cycles without the master")
        simulated.start()
        world.place(AMIRA, 4)
        wait_for(lambda: len(events.snapshot()) >= 3, what="the step after the replug")
        got = [(type(e).__name__, e.tile) for e in events.snapshot()]
    assert got == [("PlayerEntered", 3), ("PlayerLeft", 3), ("PlayerEntered", 4)]


def test_a_restarted_agent_never_reuses_a_sequence_number(fast_floor: Callable[..., Deployment]) -> None:
    deployment = fast_floor(error_rate=0.0)
    floor = find_floor(deployment)
    world = FloorWorld(floor.tiles, floor.columns)
    world.place(AMIRA, 1)
    seqs: list[int] = []
    with open_session(deployment) as session:
        for _run in range(2):
            scope = DeviceScope()
            floor_world(scope, floor, world)
            with FloorAgent(deployment, floor, scope=scope).start(session) as agent:
                wait_for(lambda a=agent: bool(a.cycle()), what="amira entering")
                seqs.append(agent.seq_base + 1)
    assert seqs[1] > seqs[0]


def test_the_agent_says_what_it_opened_and_closes_it(fast_floor: Callable[..., Deployment], tmp_path: Path) -> None:
    deployment = fast_floor(error_rate=0.0)
    with open_session(deployment) as session:
        agent = FloorAgent(deployment, find_floor(deployment)).start(session)
        (driver,) = agent.masters.values()
        assert isinstance(driver, SimMasterDriver)
        pty = driver.device.path
        description = agent.describe()
        assert agent.token_key == "school/test/agents/floor/f1"
        agent.close()
    assert description == (
        f"floor agent f1 on school/test/floor/f1 (m1: 6 tiles, sim:// on {pty}; "
        f"students in {tmp_path / 'students.sqlite3'})"
    )
    assert not Path(pty).exists() and not driver.is_open


def test_the_registry_of_a_deployment_is_in_its_folder(zenoh_endpoint: str, tmp_path: Path) -> None:
    text = fast_floor_text(zenoh_endpoint, "x", 0.0).replace('students_db = "sqlite:///x"', "")
    deployment = parse_deployment(text, root=str(tmp_path / "room"))
    with open_session(deployment) as session, FloorAgent(deployment, find_floor(deployment)).start(session) as agent:
        assert agent.registry is not None and [s.id for s in agent.registry.list()] == ["amira", "omar"]
    assert (tmp_path / "room" / "var" / "students.sqlite3").exists()


def test_a_floor_without_masters_and_a_sim_master_without_its_floor_are_errors(
    fast_floor: Callable[..., Deployment],
) -> None:
    deployment = fast_floor()
    floor = find_floor(deployment)
    with pytest.raises(FloorError, match="floor 'f1' has no masters"):
        FloorAgent(deployment, msgspec.structs.replace(floor, masters=()))
    with pytest.raises(ReaderSpecError, match="a simulated master is opened for a floor's master"):
        open_device("master", "sim://")
