"""`roomsense floor simulate` and `roomsense agent floor` as real processes on a real Zenoh router."""

from __future__ import annotations

from pathlib import Path

import zenoh

from roomsense.agents.runtime import load_deployment
from roomsense.protocol.messages import FloorEvent, Occupancy, PlayerEntered

from ...support.waiting import wait_for
from .floorkit import Collector, roomsense_process, stop_process


def test_agent_process_on_simulated_master_process(
    fast_floor_dir: Path, zenoh_client: zenoh.Session, tmp_path: Path
) -> None:
    folder = fast_floor_dir
    keys = load_deployment(folder).keys
    events, snapshots = Collector(FloorEvent), Collector(Occupancy)
    simulator = roomsense_process("floor", "simulate", "-d", str(folder), "--link-dir", str(tmp_path / "tty"))
    agent = None
    try:
        assert simulator.stdout is not None
        line = simulator.stdout.readline().strip()
        assert line == f"m1=master://{tmp_path / 'tty' / 'f1-m1'}", line
        with (
            zenoh_client.declare_subscriber(keys.floor_events("f1"), events),
            zenoh_client.declare_subscriber(keys.floor_occupancy("f1"), snapshots),
        ):
            agent = roomsense_process("agent", "floor", "-d", str(folder), "--master", line)
            wait_for(lambda: len(snapshots.snapshot()) >= 5, timeout=20, what="occupancy from the agent process")
            tokens = [str(r.ok.key_expr) for r in zenoh_client.liveliness().get(keys.agent("floor", "*"), timeout=5)]
            assert tokens == ["school/test/agents/floor/f1"]
            wait_for(lambda: len(events.snapshot()) >= 2, timeout=20, what="the walking children")
        assert stop_process(agent) == 0
        assert agent.stdout is not None
        assert f"roomsense floor agent f1 on school/test/floor/f1 (m1: 6 tiles, {line[3:]} on" in agent.stdout.read()
        entered = {e.object for e in events.snapshot() if isinstance(e, PlayerEntered)}
        assert entered <= {"amira", "omar"} and entered
        assert all(s.floor == "f1" for s in snapshots.snapshot())
    finally:
        if agent is not None:
            stop_process(agent)
        assert stop_process(simulator) == 0
    assert not (tmp_path / "tty" / "f1-m1").exists()


def test_agent_with_an_unknown_master_override_fails_with_a_clear_message(fast_floor_dir: Path) -> None:
    agent = roomsense_process("agent", "floor", "-d", str(fast_floor_dir), "--master", "m7=master:///dev/null")
    _, err = agent.communicate(timeout=20)
    assert agent.returncode == 2
    assert "--master names no master of floor 'f1': m7" in err
