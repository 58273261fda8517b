"""A shipped recording replayed into a fresh prefix: a real context agent and history store take it as a live room."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.recording.files import RecordingFile
from roomsense.agents.recording.replayer import Replayer
from roomsense.kqml.client import KqmlClient
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import Pose
from roomsense.protocol.recording import Sample

from ...support.replies import get_json
from ...support.waiting import wait_for
from .conftest import RECORDINGS, Collected


def test_route_one_replayed_gives_its_zone_entries_and_its_history(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    deployment = room("replay-1")
    keys = deployment.keys
    client = sessions()
    events = Collected(client, keys.context_events())
    poses = Collected(client, keys.object_pose("stand"), Pose)
    backend = SqliteBackend(f"sqlite:///{tmp_path}/history.sqlite3")
    recording = RECORDINGS / "test1.jsonl"
    recorded_poses = sum(
        1 for r in RecordingFile(recording).records() if isinstance(r, Sample) and r.key.endswith("/pose")
    )
    replayer = Replayer(deployment, recording, prefix=keys.prefix, speed=20.0)
    try:
        with (
            ContextAgent(deployment).start(sessions()) as context,
            HistoryAgent(deployment, backend).start(sessions()),
        ):
            with replayer.start(sessions()):
                replayer.run(threading.Event())
                wait_for(lambda: len(poses.messages) == recorded_poses, what="every replayed pose")
                # the route of the paper's test 1 (Table III): into the sunlit corner and out, then onto the stage
                wait_for(lambda: len(_zones(events)) >= 3, what="three zone events of the stand")
                assert _zones(events)[:3] == [
                    ("zone-entered", "sunlit"),
                    ("zone-left", "sunlit"),
                    ("zone-entered", "stage"),
                ]
                stand = get_json(client, f"{keys.prefix}/context/objects/stand")
                assert stand["pose"]["hlc"] == poses.messages[-1].hlc  # the room's state is the replayed one
                trajectory = wait_for(
                    lambda: _full(
                        get_json(client, f"{keys.prefix}/history/objects/stand/trajectory"), len(poses.messages)
                    ),
                    what="the whole trajectory stored",
                )
                stats = get_json(client, f"{keys.prefix}/context/stats")
            # the recorded agent stopped at the end of the recording: its token went, and the stand is lost
            wait_for(lambda: "object-lost" in events.types("stand"), what="object-lost at the end")
            assert context.garbage.total == 0, context.garbage
            assert _zones(events) == [
                ("zone-entered", "sunlit"),
                ("zone-left", "sunlit"),
                ("zone-entered", "stage"),
                ("zone-left", "stage"),  # back to where the route starts
            ]
            assert "facing-began" in events.types("stand")  # its heading is the recorded one
    finally:
        backend.close()
    assert stats["garbage"] == {} and stats["held"] == 0
    # every pose came from the replaying session, numbered above the recording's, within its timestamp's skew
    recorded = list(poses.messages)
    assert all(p.hlc == str(s.timestamp) for p, s in zip(recorded, poses.samples, strict=True))
    assert all(p.room == "replay-1" for p in recorded)
    seqs = [p.seq for p in recorded]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert trajectory["count"] == len(recorded)


def _zones(events: Collected) -> list[tuple[str, str]]:
    return [(kind, message.zone) for kind, message in events.named("stand") if kind.startswith("zone-")]


def _full(trajectory: Any, count: int) -> Any:
    return trajectory if isinstance(trajectory, dict) and trajectory.get("count") == count else None


def test_a_kqml_subscriber_of_the_prefix_sees_the_replayed_route(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session]
) -> None:
    deployment = room("replay-kqml")
    replayer = Replayer(deployment, RECORDINGS / "test1.jsonl", prefix=deployment.keys.prefix, speed=20.0)
    with ContextAgent(deployment).start(sessions()) as context:
        server = context.serve_kqml("127.0.0.1", 0)

        async def subscribe() -> list[Any]:
            seen: list[Any] = []
            async with KqmlClient("127.0.0.1", server.port, name="viewer") as kqml:
                updates = await kqml.subscribe("(in-zone stand ?zone)")
                assert await updates.next(timeout=10.0) is None  # nothing of the stand before the replay
                with replayer.start(sessions()):
                    runner = threading.Thread(target=replayer.run, args=(threading.Event(),))
                    runner.start()
                    while ("in-zone", "stand", "stage") not in seen:
                        seen.append(await updates.next(timeout=20.0))
                    await asyncio.to_thread(runner.join, 30.0)
                await updates.cancel()
            return seen

        seen = asyncio.run(asyncio.wait_for(subscribe(), 60.0))
    assert ("in-zone", "stand", "sunlit") in seen
    assert seen.index(("in-zone", "stand", "sunlit")) < seen.index(("in-zone", "stand", "stage"))
