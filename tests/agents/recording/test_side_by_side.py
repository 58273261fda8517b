"""A live room and a replay of the same room into another prefix, on one router: neither disturbs the other."""

from __future__ import annotations

import threading
from collections.abc import Callable

import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.recording.replayer import Replayer
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import Pose

from ...support.replies import get_json
from ...support.scripted import ScriptedObject
from ...support.waiting import wait_for
from .conftest import RECORDINGS, Collected


def test_a_live_room_and_a_replay_of_it_side_by_side(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session]
) -> None:
    live, replayed = room("smart-room"), room("replay")  # the recording's own prefix, and a fresh one
    client = sessions()
    live_events = Collected(client, live.keys.context_events())
    live_poses = Collected(client, live.keys.object_pose("*"), Pose)
    replay_events = Collected(client, replayed.keys.context_events())
    stand_session = sessions()
    with (
        ContextAgent(live).start(sessions()) as live_context,
        ContextAgent(replayed).start(sessions()) as replay_context,
    ):
        stand = ScriptedObject(stand_session, live, "stand")  # the live room's own stand, on the stage
        try:
            stand.place(100.0, 100.0, heading=0.0)
            wait_for(lambda: live_events.types("stand") == ["zone-entered"], what="the live stand on the stage")
            replayer = Replayer(replayed, RECORDINGS / "test1.jsonl", prefix=replayed.keys.prefix, speed=20.0)
            with replayer.start(sessions()):
                stop = threading.Event()
                runner = threading.Thread(target=replayer.run, args=(stop,))
                runner.start()
                for i in range(20):  # the live stand moves a little on the stage meanwhile
                    stand.place(100.0 + i, 100.0, heading=0.0)
                runner.join(30.0)
            wait_for(lambda: "object-lost" in replay_events.types("stand"), what="the replay's end")
            assert {("zone-entered", "sunlit"), ("zone-entered", "stage")} <= {
                (kind, getattr(m, "zone", "")) for kind, m in replay_events.named("stand")
            }
            live_stand = get_json(client, f"{live.keys.prefix}/context/objects/stand")
            assert live_stand["alive"] is True and live_stand["pose"]["x"] == 119.0
            assert live_stand["pose"]["estimator"] == "scripted"
            live_stats = get_json(client, f"{live.keys.prefix}/context/stats")
        finally:
            stand.close()
    # the live room heard only its own stand: no sample of the replay, nothing refused, no event of the route
    zid = str(stand_session.zid())
    assert live_poses.messages and all(p.hlc.endswith(zid) for p in live_poses.messages)
    assert all(p.x >= 100.0 and p.estimator == "scripted" for p in live_poses.messages)
    live_zones = [(kind, m.zone) for kind, m in live_events.named("stand") if kind.startswith("zone-")]
    assert live_zones[0] == ("zone-entered", "stage") and ("zone-entered", "sunlit") not in live_zones
    assert live_stats["garbage"] == {} and live_stats["conflicts"] == {}
    assert live_context.garbage.total == 0 and replay_context.garbage.total == 0
