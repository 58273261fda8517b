"""kill -9 the context agent process and restart it: its state comes back from the object agents, nobody moving."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from roomsense.protocol.deployment import Deployment

from ...support.processes import kill_if_running, start_logged, start_object_agent, terminate_all
from ...support.rooms import CARPET, cart


def start_context_agent(deployment_dir: Path, log: Path) -> subprocess.Popen[bytes]:
    return start_logged(log, "-v", "agent", "context", "-d", str(deployment_dir), "--no-kqml")


def objects_view(client: zenoh.Session, deployment: Deployment) -> dict[str, Any]:
    replies = [r for r in client.get(f"{deployment.keys.prefix}/context/objects", timeout=2.0) if r.ok is not None]
    return {o["id"]: o for o in json.loads(replies[0].ok.payload.to_bytes())} if replies else {}


def complete(view: dict[str, Any]) -> bool:
    """The full expected state: poses, zones, proximity and liveness of all three objects."""
    if sorted(view) != ["a", "b", "c"]:
        return False
    a, b, c = view["a"], view["b"], view["c"]
    if a["pose"] is None or b["pose"] is None or c["pose"] is None:
        return False
    return (
        (a["pose"]["x"], a["pose"]["y"], b["pose"]["x"], c["pose"]["x"]) == (100.0, 100.0, 150.0, 500.0)
        and a["zones"] == ["stage"]
        and b["zones"] == ["stage"]
        and c["zones"] == ["audience"]
        and a["near"] == ["b"]
        and c["near"] == []
        and {"target": "b", "kind": "object"} in a["facing"]
        and all(o["alive"] is True for o in view.values())
    )


def test_kill_9_and_restart_restores_the_full_state(
    tmp_path: Path,
    deployment_dir: Path,
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    wait: Any,
) -> None:
    a, b, c = scripted("a"), scripted("b"), scripted("c")
    a.place(100.0, 100.0, heading=0.0)
    b.place(150.0, 100.0, heading=180.0)
    c.place(500.0, 100.0, heading=None)
    published = {o.object_id: o.agent.last_seq for o in (a, b, c)}
    client = sessions()
    log = tmp_path / "context.log"
    first = start_context_agent(deployment_dir, log)
    try:
        wait(lambda: complete(objects_view(client, deployment)), timeout=30.0, what="the first agent's state")
        first.send_signal(signal.SIGKILL)
        assert first.wait(timeout=10.0) == -signal.SIGKILL
    finally:
        kill_if_running(first)
    started = time.monotonic()
    second = start_context_agent(deployment_dir, log)
    try:
        wait(lambda: complete(objects_view(client, deployment)), timeout=30.0, what="the restarted agent's state")
        print(f"context state complete {time.monotonic() - started:.2f} s after the restart (process start included)")
        assert {o.object_id: o.agent.last_seq for o in (a, b, c)} == published  # nobody moved or published
        second.send_signal(signal.SIGTERM)
        assert second.wait(timeout=15.0) == 0, log.read_text()
    finally:
        kill_if_running(second)


CARPET_ROOM = (
    """
site = "lab"
room = "procs"

[zenoh]
connect = ["{endpoint}"]

[kqml]
enabled = false

[context]
proximity_cm = 100.0

[agent]
scan_hz = 20.0

"""
    + CARPET
    + """
[[zones]]
id = "stage"
polygon = [[0.0, 0.0], [200.0, 0.0], [200.0, 180.0], [0.0, 180.0]]

[[zones]]
id = "window"
polygon = [[220.0, 0.0], [300.0, 0.0], [300.0, 180.0], [220.0, 180.0]]
"""
    + "".join(
        cart(name, motion=f'{{ route = "static", waypoints = [[{x}, 90.0, {heading}]], miss = 0.0, neighbour = 0.0 }}')
        for name, x, heading in (("a", 80.0, 0.0), ("b", 140.0, 180.0), ("c", 265.0, 90.0))
    )
)


def latest_poses(client: zenoh.Session, prefix: str) -> dict[str, Any]:
    poses = {}
    for reply in client.get(f"{prefix}/objects/*/state", timeout=2.0, consolidation=zenoh.ConsolidationMode.NONE):
        if reply.ok is not None:
            body = json.loads(reply.ok.payload.to_bytes())
            poses[body["object"]] = body["pose"]
    return poses


def where(pose: dict[str, Any] | None) -> tuple[float, float, float | None] | None:
    return None if pose is None else (pose["x"], pose["y"], pose["heading"])


def test_kill_9_with_real_object_agent_processes(
    tmp_path: Path, zenoh_endpoint: str, sessions: Callable[[], zenoh.Session], wait: Any
) -> None:
    folder = tmp_path / "procs"
    folder.mkdir()
    (folder / "deployment.toml").write_text(CARPET_ROOM.replace("{endpoint}", zenoh_endpoint))
    client = sessions()
    prefix = "lab/procs"
    log = tmp_path / "agents.log"
    processes = [start_object_agent(folder, name, log, "--keepalive", "3600") for name in ("a", "b", "c")]
    try:
        wait(lambda: all(latest_poses(client, prefix).get(n) for n in "abc"), timeout=30.0, what="three object agents")
        time.sleep(0.3)  # let the static objects settle (placed), then nothing is published any more
        poses = latest_poses(client, prefix)

        def view() -> dict[str, Any]:
            replies = [r for r in client.get(f"{prefix}/context/objects", timeout=2.0) if r.ok is not None]
            return {o["id"]: o for o in json.loads(replies[0].ok.payload.to_bytes())} if replies else {}

        def restored() -> bool:
            objects = view()
            return (
                sorted(objects) == ["a", "b", "c"]
                and all(where(objects[n]["pose"]) == where(poses[n]) for n in "abc")
                and [objects[n]["zones"] for n in "abc"] == [["stage"], ["stage"], ["window"]]
                and objects["a"]["near"] == ["b"]
                and all(o["alive"] is True for o in objects.values())
            )

        context = start_context_agent(folder, log)
        wait(restored, timeout=30.0, what="the first context agent's state")
        context.send_signal(signal.SIGKILL)
        context.wait(timeout=10.0)
        started = time.monotonic()
        context = start_context_agent(folder, log)
        wait(restored, timeout=30.0, what="the restarted context agent's state")
        print(f"state of 3 real object agents back {time.monotonic() - started:.2f} s after the restart")
        now = latest_poses(client, prefix)
        assert {n: where(now[n]) for n in "abc"} == {n: where(poses[n]) for n in "abc"}  # nobody moved
        context.send_signal(signal.SIGTERM)
        assert context.wait(timeout=15.0) == 0
    finally:
        terminate_all([*processes, locals().get("context")])
