"""The location server and terminals through a real Zenoh router (in-process, loopback)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import pytest
import zenoh

from roomsense.agents.location.client import request_estimate
from roomsense.agents.location.errors import EstimateQueryError
from roomsense.agents.location.repository import find_terminal
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import TerminalAgent
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import SampleWorker, decode_sample, open_session, put_message
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import DetectedTag, LocationEstimate, Pose, TagList

from ..support.waiting import eventually

ROOT = Path(__file__).resolve().parents[2]
DEPLOYMENT = ROOT / "deployments" / "tag-grid"


def deployment_on(endpoint: str) -> Deployment:
    deployment = load_deployment(DEPLOYMENT)
    return msgspec.structs.replace(deployment, zenoh=msgspec.structs.replace(deployment.zenoh, connect=(endpoint,)))


class Collector:
    """Decodes every sample on a key into a list (off the receive path)."""

    def __init__(self, session: zenoh.Session, key: str, kind: type) -> None:
        self.items: list = []
        self._lock = threading.Lock()
        self._kind = kind
        self.worker = SampleWorker(self._add, name=f"collect-{key}")
        self.subscriber = session.declare_subscriber(key, self.worker)

    def _add(self, sample: zenoh.Sample) -> None:
        item = decode_sample(sample, self._kind)
        with self._lock:
            self.items.append(item)

    def close(self) -> None:
        self.subscriber.undeclare()
        self.worker.close()


def square_taglist(terminal: str = "phone-1", seq: int = 1) -> TagList:
    # g2-2 (100, 100), g2-3 (200, 100), g3-2 (100, 200), g3-3 (200, 200), all at the same RSS
    tags = tuple(DetectedTag(tag=t, rss=-45.0) for t in ("g2-2", "g2-3", "g3-2", "g3-3"))
    return TagList(terminal=terminal, seq=seq, time=100.0, tags=tags, hlc="")


def test_terminal_taglists_come_back_as_estimates_and_poses(zenoh_endpoint: str) -> None:
    deployment = deployment_on(zenoh_endpoint)
    keys = deployment.keys
    with (
        open_session(deployment) as server_session,
        open_session(deployment) as terminal_session,
        open_session(deployment) as app_session,
    ):
        poses = Collector(app_session, keys.object_pose("*"), Pose)
        estimates = Collector(app_session, keys.location("*", "estimate"), LocationEstimate)
        try:
            with (
                LocationServer(deployment, server_session) as server,
                TerminalAgent(deployment, find_terminal(deployment, "phone-2"), terminal_session) as terminal,
            ):
                time.sleep(0.3)  # let the subscriptions propagate through the router
                truths = []
                for _ in range(5):
                    terminal.scan_once(0.5)
                    truths.append(tuple(terminal.device.position))
                assert terminal.wait_for_estimates(5)
                assert eventually(lambda: len(poses.items) >= 5 and len(estimates.items) >= 5)
                assert server.counters.estimates == 5
        finally:
            poses.close()
            estimates.close()
    assert [p.seq for p in poses.items] == [1, 2, 3, 4, 5]
    for pose, estimate, truth in zip(poses.items, estimates.items, truths, strict=True):
        assert pose.object == estimate.terminal == "phone-2"
        assert pose.estimator == "ml"
        assert (pose.x, pose.y) == (estimate.x, estimate.y)
        assert pose.heading is None and pose.room == "tag-grid"
        assert estimate.hlc and estimate.time > 0
        assert ((estimate.x - truth[0]) ** 2 + (estimate.y - truth[1]) ** 2) ** 0.5 < 150.0


def test_queryable_answers_taglists_and_rejects_bad_ones_without_stopping(zenoh_endpoint: str) -> None:
    deployment = deployment_on(zenoh_endpoint)
    with (
        open_session(deployment) as server_session,
        open_session(deployment) as client,
        LocationServer(deployment, server_session) as server,
    ):
        time.sleep(0.2)
        estimate = request_estimate(client, deployment.keys, square_taglist())
        assert (estimate.terminal, estimate.seq, estimate.algorithm) == ("phone-1", 1, "wa")
        assert (estimate.x, estimate.y) == pytest.approx((150.0, 150.0))
        ml = request_estimate(client, deployment.keys, square_taglist(), algorithm="ml")
        assert ml.algorithm == "ml" and (ml.x, ml.y) == pytest.approx((150.0, 150.0))

        unknown = TagList(terminal="phone-1", seq=2, time=1.0, tags=(DetectedTag("nope", -40.0),))
        with pytest.raises(EstimateQueryError, match="none of its 1 tags is in the repository"):
            request_estimate(client, deployment.keys, unknown)
        replies = list(client.get(server.query_key, payload=b'{"type": "tag-list", "terminal": 5}', timeout=5))
        assert len(replies) == 1 and replies[0].err is not None
        assert b"$.terminal" in replies[0].err.payload.to_bytes()

        again = request_estimate(client, deployment.keys, square_taglist(seq=3))
        assert again.seq == 3
        assert server.counters.rejected == 2
        assert server.counters.estimates == 3


def test_malformed_taglist_samples_are_counted_and_skipped(zenoh_endpoint: str) -> None:
    deployment = deployment_on(zenoh_endpoint)
    keys = deployment.keys
    with open_session(deployment) as server_session, open_session(deployment) as client:
        estimates = Collector(client, keys.location("*", "estimate"), LocationEstimate)
        try:
            with LocationServer(deployment, server_session) as server:
                time.sleep(0.3)
                client.put(keys.location("phone-1", "taglist"), b"not json")
                client.put(keys.location("phone-1", "taglist"), msgspec.json.encode(square_taglist("phone-2")))
                client.put(keys.location("phone-1", "taglist"), msgspec.json.encode(square_taglist("phone-1", 9)))
                assert eventually(lambda: len(estimates.items) == 1 and server.counters.taglists == 3)
                assert server.counters.rejected == 2
        finally:
            estimates.close()
    assert estimates.items[0].seq == 9


def test_user_based_terminal_publishes_its_own_pose(zenoh_endpoint: str) -> None:
    deployment = deployment_on(zenoh_endpoint)
    with open_session(deployment) as terminal_session, open_session(deployment) as app:
        poses = Collector(app, deployment.keys.object_pose("tablet"), Pose)
        try:
            time.sleep(0.3)
            with TerminalAgent(deployment, find_terminal(deployment, "tablet"), terminal_session) as terminal:
                assert terminal.mode == "user"
                for _ in range(3):
                    terminal.scan_once(1.0)
            assert eventually(lambda: len(poses.items) + terminal.failures >= 3)
        finally:
            poses.close()
    assert poses.items and all(p.estimator == "nls" and p.object == "tablet" for p in poses.items)


def _spawn(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "roomsense.agents", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_cli_server_and_terminal_processes(zenoh_endpoint: str) -> None:
    deployment = deployment_on(zenoh_endpoint)
    keys = deployment.keys
    server = _spawn("agent", "location", "-d", str(DEPLOYMENT), "-e", zenoh_endpoint)
    terminal = None
    try:
        with open_session(deployment) as app:
            alive = lambda: bool(list(app.liveliness().get(keys.agent("location", "main"), timeout=1)))  # noqa: E731
            assert eventually(alive, timeout=20)
            estimates = Collector(app, keys.location("phone-1", "estimate"), LocationEstimate)
            try:
                terminal = _spawn(
                    "agent", "location", "-d", str(DEPLOYMENT), "-e", zenoh_endpoint, "-t", "phone-1", "--duration", "3"
                )
                assert terminal.wait(timeout=30) == 0
                assert eventually(lambda: len(estimates.items) >= 1)
                estimate = request_estimate(app, keys, square_taglist("phone-1"))
                assert estimate.x == pytest.approx(150.0)
            finally:
                estimates.close()
        assert all(e.terminal == "phone-1" and e.algorithm == "wa" for e in estimates.items)
    finally:
        server.send_signal(signal.SIGTERM)
        out, _ = server.communicate(timeout=20)
        if terminal is not None and terminal.poll() is None:
            terminal.kill()
    assert server.returncode == 0, out
    assert "location server main" in out and "rejected" in out
    assert "terminal phone-1:" in terminal.stdout.read()


def test_msgpack_taglists_are_understood(zenoh_endpoint: str) -> None:
    deployment = deployment_on(zenoh_endpoint)
    keys = deployment.keys
    with open_session(deployment) as server_session, open_session(deployment) as client:
        estimates = Collector(client, keys.location("*", "estimate"), LocationEstimate)
        try:
            with LocationServer(deployment, server_session):
                time.sleep(0.3)
                taglist = square_taglist("phone-2", 4)
                put_message(client, keys.location("phone-2", "taglist"), taglist, fmt="msgpack")
                assert eventually(lambda: len(estimates.items) == 1)
                replies = list(
                    client.get(
                        keys.location("estimate"),
                        payload=codec.encode(taglist, "msgpack"),
                        encoding=codec.encoding_for(taglist, "msgpack"),
                        timeout=5,
                    )
                )
        finally:
            estimates.close()
    assert (estimates.items[0].terminal, estimates.items[0].algorithm) == ("phone-2", "ml")
    answer = codec.decode(replies[0].ok.payload.to_bytes(), LocationEstimate)
    assert (answer.x, answer.y) == pytest.approx((150.0, 150.0))
