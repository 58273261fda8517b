"""Stop the room's router and start it again on the same port: agents and apps reconnect by themselves."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from functools import partial
from pathlib import Path

import zenoh

from roomsense.agents.runtime import decode_sample, open_router, open_session
from roomsense.protocol.messages import ObjectEvent, ObjectMoved, Pose

from ...support.network import free_port
from ...support.rooms import cart_room
from ...support.waiting import eventually

wait_for = partial(eventually, timeout=15.0)

DEPLOYMENT = cart_room(
    "{ waypoints = [[80.0, 90.0, 0.0], [220.0, 90.0, 0.0]], speed_cm_s = 80.0, dwell_s = 0.0 }",
    scan_hz=20.0,
)


def test_agents_reconnect_after_router_restart(tmp_path: Path) -> None:
    (tmp_path / "deployment.toml").write_text(DEPLOYMENT)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    received: list[object] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        kind = Pose if str(sample.key_expr).endswith("/pose") else ObjectEvent
        with lock:
            received.append(decode_sample(sample, kind))

    def count(kind: type) -> int:
        with lock:
            return sum(isinstance(m, kind) for m in received)

    router = open_router(listen=[endpoint])
    command = [sys.executable, "-m", "roomsense.agents", "agent", "object", "--deployment", str(tmp_path)]
    agent = subprocess.Popen(
        [*command, "--id", "cart", "--connect", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        with open_session(connect=[endpoint]) as app:
            subscriber = app.declare_subscriber("lab/test/objects/cart/*", on_sample)
            assert wait_for(lambda: count(ObjectMoved) >= 3), "events flow before the restart"

            router.close()
            time.sleep(0.5)
            with lock:
                before = len(received)
                last_seq = max(m.seq for m in received)
            router = open_router(listen=[endpoint])

            assert wait_for(lambda: count(ObjectMoved) >= 3 + 3 and len(received) > before + 10)
            with lock:
                after = [m for m in received[before:] if m.seq > last_seq]
            assert any(isinstance(m, ObjectMoved) for m in after), "events flow again after the restart"
            assert any(isinstance(m, Pose) for m in after), "poses flow again after the restart"
            subscriber.undeclare()
        assert agent.poll() is None, "the agent survived the restart"
    finally:
        agent.send_signal(signal.SIGTERM)
        output, _ = agent.communicate(timeout=15)
        router.close()
    assert agent.returncode == 0, output.decode()
