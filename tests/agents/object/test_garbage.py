"""Garbage on roomsense keys: counted and logged by consumers, answered with errors by queryables, nothing crashes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.runtime import open_session
from roomsense.protocol.deployment import parse_deployment

from ...support.rooms import cart_room
from ...support.waiting import eventually

DEPLOYMENT = cart_room(
    "{ waypoints = [[80.0, 90.0, 0.0], [220.0, 90.0, 0.0]], speed_cm_s = 80.0, dwell_s = 0.3 }",
    scan_hz=20.0,
    placed_after_s=0.2,
)

GARBAGE: list[tuple[str, bytes, str | None]] = [
    ("lab/test/objects/cart/events", b"not json at all", None),
    ("lab/test/objects/cart/events", b'{"type": "object-moved", "object": "cart", "seq": "x", "time": 1}', None),
    ("lab/test/objects/cart/events", b'{"type": "object-exploded", "object": "cart", "seq": 1, "time": 1}', None),
    ("lab/test/objects/cart/pose", b"\xff\xfe\x00garbage", "application/msgpack;roomsense/pose"),
    ("lab/test/objects/cart/pose", b"", "application/json;roomsense/pose"),
    ("lab/test/context/events", b"[1, 2, 3]", "application/json;roomsense/zone-entered"),
]


def test_garbage_is_counted_logged_and_survived(
    tmp_path: Path, zenoh_endpoint: str, run_object: Callable[..., Any]
) -> None:
    (tmp_path / "deployment.toml").write_text(DEPLOYMENT)
    deployment = parse_deployment(DEPLOYMENT)
    command = [sys.executable, "-m", "roomsense.agents", "watch", "--deployment", str(tmp_path), "--no-poses"]
    watch = subprocess.Popen(
        [*command, "--connect", zenoh_endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    errors: list[str] = []
    readers = [
        threading.Thread(target=lambda: lines.extend(watch.stdout), daemon=True),
        threading.Thread(target=lambda: errors.extend(watch.stderr), daemon=True),
    ]
    for reader in readers:
        reader.start()
    try:
        with open_session(connect=[zenoh_endpoint]) as session:
            agent = run_object(deployment)
            seen: list[str] = []
            state: list[dict] = []

            def ask(selector: str) -> list[zenoh.Reply]:
                return list(session.get(selector, timeout=5))

            assert eventually(lambda: any("object-" in line for line in lines)), "the watcher prints the cart's events"
            for key, payload, encoding in GARBAGE:
                session.put(key, payload, encoding=encoding)
            printed_before_garbage = len(lines)
            for selector in ("lab/test/objects/cart/state?since=abc", "lab/test/objects/cart/state?kind=poses"):
                [reply] = ask(selector)
                assert reply.err is not None
                seen.append(json.loads(reply.err.payload.to_bytes())["error"])
            [reply] = ask("lab/test/objects/cart/state")
            state.append(json.loads(reply.ok.payload.to_bytes()))
            assert eventually(lambda: len(lines) > printed_before_garbage + 2), "the watcher goes on printing"
        watch.send_signal(signal.SIGINT)
        watch.wait(30)
        for reader in readers:
            reader.join(5)
    finally:
        if watch.poll() is None:
            watch.kill()
    err = "".join(errors)
    assert watch.returncode == 0, err
    assert "since='abc'" in seen[0] and "kind='poses'" in seen[1]
    assert state[0]["pose"] is not None, "the agent kept publishing"
    assert f"{len(GARBAGE)} payloads could not be decoded" in err, err
    assert err.count("bad payload") == len(GARBAGE)
    assert "lab/test/objects/cart/events: bad json payload" in err and "object-exploded" in err
    assert "lab/test/context/events" in err and "lab/test/objects/cart/pose: bad msgpack payload" in err
    after = lines[printed_before_garbage:]
    assert any("object-moved" in line or "object-placed" in line for line in after), "the watcher went on"
    assert agent.agent.bad_queries == 2 and agent.agent.published_poses > 0
