"""Scripted motion (the paper's routes, waypoints, static) and the simulated object's readers."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import msgspec
import pytest

from roomsense.agents.runtime import SimulationError, load_deployment
from roomsense.agents.sim.motion import TEST1, TEST2, Motion, SimulatedObject, turn_between
from roomsense.protocol.deployment import MotionConfig, parse_deployment
from roomsense.protocol.estimators import estimate
from roomsense.protocol.messages import TagRead

from ...support.rooms import cart

ROOT = Path(__file__).resolve().parents[3]
SMART_ROOM = ROOT / "deployments" / "smart-room"


class ManualClock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def deployment_with(motion: str, extra: str = ""):  # type: ignore[no-untyped-def]
    text = (SMART_ROOM / "deployment.toml").read_text()
    head, _, _ = text.partition("[[objects]]")
    return parse_deployment(f"{head}\n{extra}\n{cart(motion=motion)}")


def test_paper_routes_hold_the_papers_true_poses() -> None:
    assert len(TEST1) == 10 and TEST1[0] == (41.9, 35.6, 89.90) and TEST1[-1] == (43.6, 108.6, 88.13)
    assert len(TEST2) == 16 and {(x, y) for x, y, _ in TEST2} == {(166.1, 81.0)}
    assert [h for _, _, h in TEST2] == [22.5 * i for i in range(16)]


def test_test1_dwells_then_moves_at_the_configured_speed() -> None:
    config = MotionConfig(route="test1", dwell_s=2.0, speed_cm_s=10.0, turn_deg_s=45.0)
    motion = Motion(config)
    assert motion.pose_at(0.0) == pytest.approx(TEST1[0])
    assert motion.pose_at(1.99) == pytest.approx(TEST1[0])
    (x0, y0, h0), (x1, y1, h1) = TEST1[0], TEST1[1]
    travel = math.hypot(x1 - x0, y1 - y0) / 10.0
    halfway = motion.pose_at(2.0 + travel / 2)
    assert halfway == pytest.approx(((x0 + x1) / 2, (y0 + y1) / 2, (h0 + h1) / 2))
    assert motion.pose_at(2.0 + travel) == pytest.approx(TEST1[1])
    assert motion.pose_at(motion.period) == pytest.approx(TEST1[0])  # the route loops
    assert motion.pose_at(motion.period + 0.5) == pytest.approx(TEST1[0])


def test_test2_turns_the_short_way_through_north() -> None:
    config = MotionConfig(route="test2", dwell_s=1.0, turn_deg_s=22.5)
    motion = Motion(config)
    assert motion.pose_at(0.0) == (166.1, 81.0, 0.0)
    assert motion.pose_at(1.5) == pytest.approx((166.1, 81.0, 11.25))
    last_stop = 15 * 2.0  # 15 dwells of 1 s and 15 turns of 1 s
    assert motion.pose_at(last_stop) == pytest.approx((166.1, 81.0, 337.5))
    assert motion.pose_at(last_stop + 1.5) == pytest.approx((166.1, 81.0, 348.75))  # on to 360, not back
    assert motion.period == pytest.approx(32.0)


def test_turn_between_is_the_short_turn() -> None:
    assert turn_between(350.0, 10.0) == pytest.approx(20.0)
    assert turn_between(10.0, 350.0) == pytest.approx(-20.0)
    assert turn_between(0.0, 180.0) == pytest.approx(-180.0)


def test_waypoints_loop_and_static_stays() -> None:
    config = MotionConfig(
        route="waypoints", waypoints=((0.0, 0.0, 0.0), (30.0, 40.0, 90.0)), dwell_s=1.0, speed_cm_s=50.0
    )
    motion = Motion(config)
    # 50 cm at 50 cm/s takes 1 s, 90° at 45°/s takes 2 s: the move lasts 2 s, both end together.
    assert motion.pose_at(1.0 + 1.0) == pytest.approx((15.0, 20.0, 45.0))
    assert motion.pose_at(1.0 + 2.0) == pytest.approx((30.0, 40.0, 90.0))
    assert motion.period == pytest.approx(2 * (1.0 + 2.0))
    assert motion.pose_at(motion.period - 1.0) == pytest.approx((15.0, 20.0, 45.0))  # and back
    static = Motion(MotionConfig(route="static"), home=(150.0, 90.0, 30.0))
    assert static.pose_at(0.0) == static.pose_at(1e6) == (150.0, 90.0, 30.0)


@pytest.mark.parametrize(
    ("config", "words"),
    [
        (MotionConfig(route="waypoints"), "at least one waypoint"),
        (MotionConfig(route="test1", speed_cm_s=0.0), "speed_cm_s"),
        (MotionConfig(route="test2", dwell_s=-1.0), "dwell_s"),
    ],
)
def test_bad_motion_is_a_clear_error(config: MotionConfig, words: str) -> None:
    with pytest.raises(SimulationError, match=words):
        Motion(config)


def test_simulated_object_reads_its_readers_at_the_scripted_pose() -> None:
    deployment = deployment_with('{ route = "test1", dwell_s = 5.0, miss = 0.0, neighbour = 0.0, seed = 3 }')
    obj = deployment.object("cart")
    clock = ManualClock()
    sim = SimulatedObject(deployment, obj, clock=clock, wall=lambda: 1234.5)
    for stop in (0, 1, 2):
        assert sim.pose() == pytest.approx(TEST1[stop])
        reads = [sim.read(r) for r in ("R1", "R2", "R3", "R4")]
        present = [r for r in reads if r is not None]
        assert present, stop
        assert all(isinstance(r, TagRead) and r.time == 1234.5 and r.cell.carpet == "main" for r in present)
        pose = estimate(obj, deployment.carpet(), present)
        x, y, heading = TEST1[stop]
        assert math.dist((pose.x, pose.y), (x, y)) < 6.1
        if pose.heading is not None:
            assert abs((pose.heading - heading + 180) % 360 - 180) < 15
        # Advance to the next stop: dwell plus the move.
        clock.now += sim.motion.arrivals[stop + 1] - sim.motion.arrivals[stop]


def test_simulated_object_is_seeded() -> None:
    deployment = deployment_with('{ route = "test2", miss = 0.3, neighbour = 0.3, wrong = 0.1, seed = 11 }')
    obj = deployment.object("cart")

    def reads() -> list[TagRead | None]:
        clock = ManualClock()
        sim = SimulatedObject(deployment, obj, clock=clock, wall=lambda: 0.0)
        out = []
        for step in range(40):
            clock.now = 100.0 + step * 0.7
            out.extend(sim.read(r) for r in ("R1", "R2", "R3", "R4"))
        return out

    first = reads()
    assert first == reads()
    assert any(r is None for r in first) and any(r is not None for r in first)


def test_simulated_object_without_motion_sits_at_the_carpet_centre() -> None:
    deployment = load_deployment(SMART_ROOM)
    obj = msgspec.structs.replace(deployment.object("stand"), motion=None)
    sim = SimulatedObject(deployment, obj)
    assert sim.pose() == (150.0, 90.0, 0.0)


def test_scan_reads_all_readers_at_one_instant_and_names_uids() -> None:
    # At (150, 90) heading 0, R1 sits at (170.5, 66.5): its nearest tag is cell (6, 2) of pad (3, 2).
    tags = '[[tags]]\nuid = "E0040100AABBCCDD"\ncell = [3, 2, 6, 2]\n'
    deployment = deployment_with(
        '{ route = "static", waypoints = [[150.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }', tags
    )
    sim = SimulatedObject(deployment, deployment.object("cart"))
    reads = {r.reader: r for r in sim.scan()}
    assert set(reads) == {"R1", "R2", "R3", "R4"}
    assert len({r.time for r in reads.values()}) == 1
    r1 = reads["R1"]
    assert (r1.cell.m, r1.cell.n, r1.cell.x, r1.cell.y, r1.uid) == (3, 2, 6, 2, "E0040100AABBCCDD")
    assert all(r.uid is None for name, r in reads.items() if name != "R1")


def test_unknown_reader_is_a_clear_error() -> None:
    deployment = load_deployment(SMART_ROOM)
    sim = SimulatedObject(deployment, deployment.object("stand"))
    with pytest.raises(SimulationError, match="no reader 'R9'"):
        sim.read("R9")


def test_reads_from_many_threads_are_safe() -> None:
    deployment = load_deployment(SMART_ROOM)
    sim = SimulatedObject(deployment, deployment.object("tv"))
    errors: list[BaseException] = []
    counts = [0] * 4

    def worker(i: int) -> None:
        try:
            for _ in range(500):
                if sim.read(f"R{i + 1}") is not None:
                    counts[i] += 1
        except BaseException as exc:  # collected and asserted below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert all(c > 300 for c in counts)
