"""The location server and terminals through a real Zenoh router (in-process, loopback)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from roomsense.agents.location.client import request_estimate
from roomsense.agents.location.devices import SimulatedTerminal
from roomsense.agents.location.errors import EstimateQueryError
from roomsense.agents.location.repository import find_terminal
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import TerminalAgent
from roomsense.agents.runtime import open_session, put_message
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import DetectedTag, LocationEstimate, Pose, TagList

from ...support.waiting import eventually


def square_taglist(terminal: str = "phone-1", seq: int = 1) -> TagList:
    # g2-2 (100, 100), g2-3 (200, 100), g3-2 (100, 200), g3-3 (200, 200), all at the same RSS
    tags = tuple(DetectedTag(tag=t, rss=-45.0) for t in ("g2-2", "g2-3", "g3-2", "g3-3"))
    return TagList(terminal=terminal, seq=seq, time=100.0, tags=tags, hlc="")


def test_terminal_taglists_come_back_as_estimates_and_poses(
    tag_grid: Deployment, collect: Callable[[str, type], Any]
) -> None:
    keys = tag_grid.keys
    poses = collect(keys.object_pose("*"), Pose)
    estimates = collect(keys.location("*", "estimate"), LocationEstimate)
    with (
        open_session(tag_grid) as server_session,
        open_session(tag_grid) as terminal_session,
        LocationServer(tag_grid).start(server_session) as server,
        TerminalAgent(tag_grid, find_terminal(tag_grid, "phone-2")).start(terminal_session) as terminal,
    ):
        assert isinstance(terminal.device, SimulatedTerminal)
        time.sleep(0.3)  # let the subscriptions propagate through the router
        truths = []
        for _ in range(5):
            terminal.scan_once(0.5)
            truths.append(tuple(terminal.device.position))
        assert terminal.wait_for_estimates(5)
        assert eventually(lambda: len(poses.items) >= 5 and len(estimates.items) >= 5)
        assert server.counters.estimates == 5
    assert [p.seq for p in poses.items] == [1, 2, 3, 4, 5]
    for pose, estimate, truth in zip(poses.items, estimates.items, truths, strict=True):
        assert pose.object == estimate.terminal == "phone-2"
        assert pose.estimator == "ml"
        assert (pose.x, pose.y) == (estimate.x, estimate.y)
        assert pose.heading is None and pose.room == "tag-grid"
        assert estimate.hlc and estimate.time > 0
        assert ((estimate.x - truth[0]) ** 2 + (estimate.y - truth[1]) ** 2) ** 0.5 < 150.0


def test_queryable_answers_taglists_and_rejects_bad_ones_without_stopping(
    tag_grid: Deployment, app: zenoh.Session
) -> None:
    with open_session(tag_grid) as server_session, LocationServer(tag_grid).start(server_session) as server:
        time.sleep(0.2)
        estimate = request_estimate(app, tag_grid.keys, square_taglist())
        assert (estimate.terminal, estimate.seq, estimate.algorithm) == ("phone-1", 1, "wa")
        assert (estimate.x, estimate.y) == pytest.approx((150.0, 150.0))
        ml = request_estimate(app, tag_grid.keys, square_taglist(), algorithm="ml")
        assert ml.algorithm == "ml" and (ml.x, ml.y) == pytest.approx((150.0, 150.0))

        unknown = TagList(terminal="phone-1", seq=2, time=1.0, tags=(DetectedTag("nope", -40.0),))
        with pytest.raises(EstimateQueryError, match="none of its 1 tags is in the repository"):
            request_estimate(app, tag_grid.keys, unknown)
        replies = list(app.get(server.query_key, payload=b'{"type": "tag-list", "terminal": 5}', timeout=5))
        assert len(replies) == 1 and replies[0].err is not None
        assert b"$.terminal" in replies[0].err.payload.to_bytes()
        empty = list(app.get(server.query_key, timeout=5))
        assert len(empty) == 1 and b"the query carries no TagList payload" in empty[0].err.payload.to_bytes()

        again = request_estimate(app, tag_grid.keys, square_taglist(seq=3))
        assert again.seq == 3
        assert server.counters.rejected == 3
        assert server.counters.estimates == 3
        assert server.counters.queries == 6


def test_malformed_taglist_samples_are_counted_and_skipped(
    tag_grid: Deployment, app: zenoh.Session, collect: Callable[[str, type], Any]
) -> None:
    keys = tag_grid.keys
    estimates = collect(keys.location("*", "estimate"), LocationEstimate)
    with open_session(tag_grid) as server_session, LocationServer(tag_grid).start(server_session) as server:
        time.sleep(0.3)
        app.put(keys.location("phone-1", "taglist"), b"not json")
        app.put(keys.location("phone-1", "taglist"), msgspec.json.encode(square_taglist("phone-2")))
        app.put(keys.location("phone-1", "taglist"), msgspec.json.encode(square_taglist("phone-1", 9)))
        assert eventually(lambda: len(estimates.items) == 1 and server.counters.taglists == 3)
        assert server.counters.rejected == 2
    assert estimates.items[0].seq == 9


def test_user_based_terminal_publishes_its_own_pose(tag_grid: Deployment, collect: Callable[[str, type], Any]) -> None:
    poses = collect(tag_grid.keys.object_pose("tablet"), Pose)
    with open_session(tag_grid) as terminal_session:
        time.sleep(0.3)
        with TerminalAgent(tag_grid, find_terminal(tag_grid, "tablet")).start(terminal_session) as terminal:
            assert terminal.mode == "user"
            for _ in range(3):
                terminal.scan_once(1.0)
        assert eventually(lambda: len(poses.items) + terminal.failures >= 3)
    assert poses.items and all(p.estimator == "nls" and p.object == "tablet" for p in poses.items)
    assert terminal.estimates == len(poses.items)


def test_a_terminal_says_what_it_reads_and_takes_its_token(tag_grid: Deployment, app: zenoh.Session) -> None:
    terminal = TerminalAgent(tag_grid, find_terminal(tag_grid, "phone-1"), mode="user")
    assert terminal.describe() == (
        "terminal phone-1 (user-based, wa) at 2 Hz on lab/tag-grid/location/phone-1/*, reading sim://"
    )
    with open_session(tag_grid) as session, terminal.start(session):
        tokens = [str(r.ok.key_expr) for r in app.liveliness().get(tag_grid.keys.agent("terminal", "*"), timeout=5)]
    assert tokens == ["lab/tag-grid/agents/terminal/phone-1"]
    assert terminal.device is None  # closed with the agent


def _spawn(*args: str, cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "roomsense.agents", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_cli_server_and_terminal_processes(
    tag_grid: Deployment,
    tag_grid_dir: Path,
    zenoh_endpoint: str,
    app: zenoh.Session,
    collect: Callable[[str, type], Any],
    tmp_path: Path,
) -> None:
    keys = tag_grid.keys
    server = _spawn("agent", "location", "-d", str(tag_grid_dir), "-e", zenoh_endpoint, cwd=tmp_path)
    terminal = None
    try:
        alive = lambda: bool(list(app.liveliness().get(keys.agent("location", "main"), timeout=1)))  # noqa: E731
        assert eventually(alive, timeout=20)
        estimates = collect(keys.location("phone-1", "estimate"), LocationEstimate)
        terminal = _spawn(
            "agent",
            "location",
            "-d",
            str(tag_grid_dir),
            "-e",
            zenoh_endpoint,
            "-t",
            "phone-1",
            "--duration",
            "3",
            cwd=tmp_path,
        )
        assert terminal.wait(timeout=30) == 0
        assert eventually(lambda: len(estimates.items) >= 1)
        estimate = request_estimate(app, keys, square_taglist("phone-1"))
        assert estimate.x == pytest.approx(150.0)
        assert all(e.terminal == "phone-1" and e.algorithm == "wa" for e in estimates.items)
    finally:
        server.send_signal(signal.SIGTERM)
        out, _ = server.communicate(timeout=20)
        if terminal is not None and terminal.poll() is None:
            terminal.kill()
    assert server.returncode == 0, out
    assert "roomsense location server main: 117 tags, queryable lab/tag-grid/location/estimate" in out
    assert "location server main: " in out and "rejected" in out
    terminal_out = terminal.stdout.read()
    assert "roomsense terminal phone-1 (server-based, wa) at 2 Hz" in terminal_out
    assert "terminal phone-1:" in terminal_out


def test_msgpack_taglists_are_understood(
    tag_grid: Deployment, app: zenoh.Session, collect: Callable[[str, type], Any]
) -> None:
    keys = tag_grid.keys
    estimates = collect(keys.location("*", "estimate"), LocationEstimate)
    with open_session(tag_grid) as server_session, LocationServer(tag_grid).start(server_session):
        time.sleep(0.3)
        taglist = square_taglist("phone-2", 4)
        put_message(app, keys.location("phone-2", "taglist"), taglist, fmt="msgpack")
        assert eventually(lambda: len(estimates.items) == 1)
        replies = list(
            app.get(
                keys.location("estimate"),
                payload=codec.encode(taglist, "msgpack"),
                encoding=codec.encoding_for(taglist, "msgpack"),
                timeout=5,
            )
        )
    assert (estimates.items[0].terminal, estimates.items[0].algorithm) == ("phone-2", "ml")
    answer = codec.decode(replies[0].ok.payload.to_bytes(), LocationEstimate)
    assert (answer.x, answer.y) == pytest.approx((150.0, 150.0))


def test_the_server_answers_in_its_own_format(tag_grid: Deployment, app: zenoh.Session) -> None:
    with open_session(tag_grid) as server_session, LocationServer(tag_grid, fmt="msgpack").start(server_session):
        time.sleep(0.2)
        (reply,) = list(
            app.get(
                tag_grid.keys.location("estimate"),
                payload=codec.encode(square_taglist()),
                encoding=codec.encoding_for(square_taglist()),
                timeout=5,
            )
        )
    assert str(reply.ok.encoding) == "application/msgpack;roomsense/location-estimate"
    assert codec.decode(reply.ok.payload.to_bytes(), LocationEstimate, "msgpack").x == pytest.approx(150.0)
