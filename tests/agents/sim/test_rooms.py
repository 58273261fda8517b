"""A simulated object that walks across carpets, and in a building across rooms: its reads name their carpet,
the carry between two carpets reads nothing, and the object agent's estimator puts each pose in its room."""

from __future__ import annotations

import pytest

from roomsense.agents.object.estimation import make_estimator
from roomsense.agents.runtime import SimulationError
from roomsense.agents.sim.motion import Motion, SimulatedObject
from roomsense.protocol.building import parse_building
from roomsense.protocol.deployment import MotionConfig, parse_deployment
from roomsense.protocol.messages import Scan

from ...support.rooms import CARPET, cart

HALL_CARPET = """
[[rooms.carpets]]
id = "hall-carpet"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 2
pads_n = 2
columns = 7
rows = 11
layout = { pattern = "checkerboard", parity = 0 }
"""
WALK = (
    '{ route = "waypoints", waypoints = [[150.0, 90.0, 0.0], [60.0, 60.0, 90.0]], carpets = ["main", "hall-carpet"],'
    " dwell_s = 2.0, speed_cm_s = 50.0, miss = 0.0, neighbour = 0.0 }"
)
BUILDING = f"""
site = "lab"
[zenoh]
router_listen = ["tcp/127.0.3.1:7447"]
[[rooms]]
id = "smart-room"
router_listen = ["tcp/127.0.1.1:7447"]
kqml = {{ enabled = false }}
{CARPET.replace("[[carpets]]", "[[rooms.carpets]]")}
{cart("walker", WALK).replace("[[objects]]", "[[rooms.objects]]")}
carpet = "main"
[[rooms]]
id = "hall"
router_listen = ["tcp/127.0.2.1:7447"]
kqml = {{ enabled = false }}
{HALL_CARPET}
"""


class ManualClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_route_names_the_carpet_of_each_stop_and_a_move_between_carpets_is_a_carry() -> None:
    config = MotionConfig(
        waypoints=((150.0, 90.0, 0.0), (60.0, 60.0, 90.0), (100.0, 60.0, 90.0)),
        carpets=("main", "hall-carpet"),
        dwell_s=2.0,
        speed_cm_s=50.0,
        turn_deg_s=90.0,
    )
    motion = Motion(config, carpet="main")
    assert motion.carpets == ("main", "hall-carpet", "main")  # a stop that names none lies on the object's carpet
    move = motion.arrivals[1] - 2.0  # the carry from the first stop to the second
    assert motion.carpet_at(0.0) == "main" and motion.carpet_at(1.9) == "main"
    assert motion.carpet_at(2.0 + move / 2) is None
    assert motion.carpet_at(motion.arrivals[1] + 0.1) == "hall-carpet"
    with pytest.raises(SimulationError, match="names 3 carpets for 2 waypoints: give one per waypoint"):
        Motion(MotionConfig(waypoints=((0.0, 0.0, 0.0), (1.0, 1.0, 0.0)), carpets=("a", "b", "c")))


def test_a_walker_reads_one_rooms_carpet_then_nothing_then_the_others() -> None:
    room = parse_building(BUILDING).room("smart-room")
    clock = ManualClock()
    walker = SimulatedObject(room, room.object("walker"), clock=clock)
    estimate = make_estimator(room, room.object("walker"), "rigid")

    def pose_now() -> object:
        reads = tuple(walker.scan())
        return None if not reads else estimate(Scan(object="walker", seq=1, time=1.0, reads=reads))

    reads = walker.scan()
    assert len(reads) == 4 and {r.cell.carpet for r in reads if r.cell} == {"main"}
    here = pose_now()
    assert here is not None and (here.room, round(here.x), round(here.y)) == ("smart-room", 150, 90)
    clock.now += 2.5  # carried through the door
    assert walker.on_carpet() is None and walker.scan() == [] and walker.read("R1") is None
    clock.now += walker.motion.arrivals[1] - 2.5 + 0.5  # on the hall's carpet
    reads = walker.scan()
    assert len(reads) == 4 and {r.cell.carpet for r in reads if r.cell} == {"hall-carpet"}
    there = pose_now()
    assert there is not None and (there.room, round(there.x), round(there.y)) == ("hall", 60, 60)


def test_a_stop_on_an_unknown_carpet_is_refused_naming_the_carpets_there_are() -> None:
    text = f'site = "lab"\nroom = "test"\n{CARPET}' + cart("walker", WALK)
    deployment = parse_deployment(text.replace('"hall-carpet"]', '"nowhere"]'))
    with pytest.raises(SimulationError, match="waypoint 2 lies on carpet 'nowhere', which the deployment does not"):
        SimulatedObject(deployment, deployment.object("walker"))


def test_a_single_room_pose_is_in_its_room() -> None:
    text = f'site = "lab"\nroom = "test"\n{CARPET}' + cart("cart", '{ route = "static", miss = 0.0, neighbour = 0.0 }')
    deployment = parse_deployment(text)
    sim = SimulatedObject(deployment, deployment.object("cart"))
    pose = make_estimator(deployment, deployment.object("cart"), "rigid")(
        Scan(object="cart", seq=1, time=1.0, reads=tuple(sim.scan()))
    )
    assert pose is not None and pose.room == "test"
