"""pykqml against the running room: a real ``roomsense up`` (router, context agent with its KQML
server, history store, an object agent on simulated readers), and pykqml's KQMLModule in a subprocess
that registers bare, asks, subscribes and sees the object's moves made on Zenoh."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from ..support.network import free_port
from ..support.rooms import cart_room

DEPLOYMENT = cart_room(
    "{ waypoints = [[80.0, 90.0, 0.0], [220.0, 90.0, 0.0]], speed_cm_s = 60.0, dwell_s = 0.5, seed = 7 }", scan_hz=20.0
)

POSE = re.compile(r"^\(pose cart (\S+) (\S+) (\S+)\)$")


def wait_for_port(port: int, process: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.poll() is None, "roomsense up exited early"
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"nothing listens on KQML port {port} after {timeout} s")


@pytest.fixture
def room(tmp_path: Path) -> Iterator[int]:
    """``roomsense up`` on fresh ports; yields the KQML port."""
    folder = tmp_path / "room"
    folder.mkdir()
    (folder / "deployment.toml").write_text(DEPLOYMENT)
    kqml_port = free_port()
    command = [
        sys.executable,
        "-m",
        "roomsense.agents",
        "up",
        str(folder),
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--kqml-port",
        str(kqml_port),
        "--db",
        f"sqlite:///{tmp_path / 'history.sqlite3'}",
        "--log-dir",
        str(tmp_path / "log"),
        "--quiet",
    ]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        wait_for_port(kqml_port, process)
        yield kqml_port
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def ask(peer: Any, text: str) -> dict[str, Any]:
    peer.write(f"send {text}")
    assert peer.read()["verb"] == "sent"
    peer.write("read")
    return peer.read()


def test_pykqml_subscribes_to_a_moving_object_of_the_running_room(room: int, start_peer: Any) -> None:
    peer = start_peer("pykqml_asker.py", str(room), "py-dashboard")
    assert peer.read()["verb"] == "connected"

    # The object agent may still be starting: ask until the context has its pose.
    deadline = time.monotonic() + 20.0
    while True:
        first = ask(peer, "(ask-one :reply-with q1 :content (pose cart ?x ?y ?h))")
        if first["verb"] == "tell" or time.monotonic() > deadline:
            break
        assert first["verb"] == "sorry"
        time.sleep(0.2)
    assert first["verb"] == "tell" and first["in_reply_to"] == "q1"
    assert POSE.match(first["content"])

    answer = ask(peer, "(subscribe :reply-with s1 :content (ask-one :content (pose cart ?x ?y ?h)))")
    assert answer["verb"] == "tell" and answer["in_reply_to"] == "s1"
    xs = {float(POSE.match(answer["content"]).group(1))}
    while len(xs) < 4:  # the cart drives between x = 80 and x = 220 cm: every update is a new pose
        peer.write("read")
        update = peer.read()
        assert update["verb"] == "tell" and update["in_reply_to"] == "s1", update
        match = POSE.match(update["content"])
        assert match, update["content"]
        x = float(match.group(1))
        assert 40.0 < x < 260.0
        xs.add(x)

    discarded = ask(peer, "(discard :in-reply-to s1 :reply-with d1)")
    # updates already in flight may arrive before the discard's reply
    while discarded["verb"] == "tell" and discarded["in_reply_to"] == "s1":
        peer.write("read")
        discarded = peer.read()
    assert discarded["verb"] == "reply" and discarded["in_reply_to"] == "d1"

    missing = ask(peer, "(ask-one :reply-with q2 :content (pose no-such-object ?x ?y ?h))")
    assert missing["verb"] == "sorry" and missing["in_reply_to"] == "q2"

    unknown = ask(peer, "(ask-one :reply-with q3 :content (colour-of cart ?c))")
    assert unknown["verb"] == "error" and unknown["in_reply_to"] == "q3"
    assert "colour-of" in (unknown["comment"] or unknown["text"])
