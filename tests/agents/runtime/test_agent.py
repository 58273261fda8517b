"""The one agent lifetime: declare, token, describe, run, ordered stop, for any Agent subclass."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime import Agent, AgentError, Bus, QueryRefused, Request, open_session, run_agents
from roomsense.protocol.deployment import Deployment, parse_deployment
from roomsense.protocol.errors import DecodeError

from ...support.waiting import eventually


def room(endpoint: str) -> Deployment:
    return parse_deployment(f'site = "lab"\nroom = "r"\n[zenoh]\nconnect = ["{endpoint}"]\n')


class Recorder(Agent):
    """Counts samples on objects/*/pose, answers lab/r/recorder/**, and writes down the order of its life."""

    kind = "recorder"

    def __init__(self, deployment: Deployment, agent_id: str = "main", *, fail_in_run: bool = False) -> None:
        super().__init__(deployment, agent_id)
        self.events: list[str] = []
        self.samples = 0
        self.fail_in_run = fail_in_run
        self.token_seen_at_declare: bool | None = None

    def declare(self, bus: Bus) -> None:
        self.events.append("declare")
        self.worker = bus.worker(self._count)
        bus.subscribe(bus.keys.object_pose("*"), self.worker.push)
        bus.serve(f"{bus.keys.prefix}/recorder/**", self._answer)
        self.publisher = bus.publisher(f"{bus.keys.prefix}/recorder/out")

    def _count(self, _sample: zenoh.Sample) -> None:
        time.sleep(0.005)  # slower than the sender: the worker must drain before stop()
        self.samples += 1

    def _answer(self, request: Request) -> Any:
        match request.path:
            case ["recorder", "count"]:
                return {"samples": self.samples, "params": request.params}
            case ["recorder", "bad-payload"]:
                raise DecodeError("not a pose")
            case ["recorder", "crash"]:
                raise RuntimeError("boom")
        raise QueryRefused(f"unknown recorder key {'/'.join(request.path)!r}")

    def run(self, stop: threading.Event) -> None:
        self.events.append("run")
        if self.fail_in_run:
            raise AgentError("the recorder's loop failed")
        stop.wait()

    def quiesce(self) -> None:
        self.events.append(f"quiesce with {self.worker.received} received")  # its subscriber still declared

    def stop(self) -> None:
        self.events.append(f"stop after {self.samples} samples")
        self.publisher.put(b"last words")  # outputs are still declared in stop()

    def describe(self) -> str:
        return f"recorder {self.agent_id} on {self.keys.prefix}"


def _tokens(session: zenoh.Session) -> list[str]:
    return sorted(
        str(reply.ok.key_expr) for reply in session.liveliness().get("lab/r/agents/**", timeout=2) if reply.ok
    )


def test_start_declares_then_takes_the_token_and_close_undeclares_in_order(zenoh_endpoint: str) -> None:
    deployment = room(zenoh_endpoint)
    with open_session(deployment) as watcher, open_session(deployment) as agent_session:
        last_words: list[bytes] = []
        watcher.declare_subscriber("lab/r/recorder/out", lambda s: last_words.append(s.payload.to_bytes()))
        agent = Recorder(deployment).start(agent_session)
        assert agent.started and agent.token_key == "lab/r/agents/recorder/main"
        assert eventually(lambda: _tokens(watcher) == ["lab/r/agents/recorder/main"], timeout=5)
        for n in range(200):
            watcher.put(f"lab/r/objects/o{n % 3}/pose", b"{}")
        assert eventually(lambda: agent.worker.received == 200, timeout=5)
        assert agent.samples < 200  # still handling: close() lets the worker finish before stop()
        agent.close()
        assert agent.events == ["declare", "quiesce with 200 received", "stop after 200 samples"]
        assert eventually(lambda: last_words == [b"last words"], timeout=5)
        assert eventually(lambda: _tokens(watcher) == [], timeout=5)
        assert not list(watcher.get("lab/r/recorder/count", timeout=1))
        agent.close()  # twice is harmless
        with pytest.raises(AgentError, match="not started"):
            _ = agent.bus


def test_served_answers_refusals_and_internal_errors(zenoh_endpoint: str) -> None:
    deployment = room(zenoh_endpoint)
    with open_session(deployment) as asking, open_session(deployment) as serving, Recorder(deployment) as agent:
        agent.start(serving)

        def ask(selector: str) -> tuple[str, Any]:
            (reply,) = list(asking.get(selector, timeout=5))
            if reply.ok is not None:
                assert str(reply.ok.encoding) == "application/json"
                return "ok", json.loads(reply.ok.payload.to_bytes())
            return "err", json.loads(reply.err.payload.to_bytes())["error"]

        assert eventually(lambda: list(asking.get("lab/r/recorder/count", timeout=1)), timeout=5)  # routes known
        assert ask("lab/r/recorder/count?a=1;b=x") == ("ok", {"samples": 0, "params": {"a": "1", "b": "x"}})
        assert ask("lab/r/recorder/nothing") == ("err", "unknown recorder key 'recorder/nothing'")
        assert ask("lab/r/recorder/bad-payload") == ("err", "not a pose")
        assert ask("lab/r/recorder/crash") == ("err", "internal error: RuntimeError: boom")
        assert ask("lab/**/count")[0] == "err"  # a wildcard outside the agent's prefix form is refused, not a crash


def test_a_second_start_and_a_failing_declare_are_clean(zenoh_endpoint: str) -> None:
    deployment = room(zenoh_endpoint)

    class Broken(Recorder):
        def declare(self, bus: Bus) -> None:
            super().declare(bus)
            raise AgentError("cannot open the device")

    with open_session(deployment) as session:
        agent = Recorder(deployment).start(session)
        with pytest.raises(AgentError, match="already started"):
            agent.start(session)
        agent.close()
        broken = Broken(deployment, "b")
        with pytest.raises(AgentError, match="cannot open the device"):
            broken.start(session)
        assert not broken.started
        assert eventually(lambda: _tokens(session) == [], timeout=5)


def test_run_agents_runs_several_agents_for_a_duration_and_says_who_they_are(zenoh_endpoint: str) -> None:
    deployment = room(zenoh_endpoint)
    said: list[str] = []
    agents = [Recorder(deployment, "one"), Recorder(deployment, "two")]
    started = time.monotonic()
    run_agents(agents, duration_s=0.5, announce=said.append)
    assert 0.5 <= time.monotonic() - started < 5.0
    assert said[0].startswith("deployment (given in code) (lab/r); zenoh ") and f"via {zenoh_endpoint}" in said[0]
    assert said[1:] == ["recorder one on lab/r", "recorder two on lab/r"]
    assert [a.events[:2] for a in agents] == [["declare", "run"], ["declare", "run"]]
    assert all(a.events[-1].startswith("stop after") and not a.started for a in agents)


def test_run_agents_stops_everyone_when_one_loop_fails_and_raises_its_error(zenoh_endpoint: str) -> None:
    deployment = room(zenoh_endpoint)
    healthy, failing = Recorder(deployment, "ok"), Recorder(deployment, "bad", fail_in_run=True)
    with pytest.raises(AgentError, match="loop failed"):
        run_agents([healthy, failing], announce=lambda _text: None)
    assert not healthy.started and not failing.started
    assert healthy.events[-1].startswith("stop after")


def test_run_agents_overrides_reach_the_session() -> None:
    deployment = room("tcp/127.0.0.1:1")  # nobody listens there
    with pytest.raises(Exception, match="zenoh"):
        run_agents(Recorder(deployment), overrides={"connect": ["tcp/127.0.0.1:1"], "mode": "client"})


class Exclusive(Recorder):
    exclusive = True
    exclusive_wait_s = 1.5


def test_an_exclusive_agent_is_live_once(zenoh_endpoint: str) -> None:
    """A second agent with a live one's kind and id waits for the first one's token, and is refused if it stays."""
    deployment = room(zenoh_endpoint)
    with open_session(deployment) as first_session, open_session(deployment) as second_session:
        first = Exclusive(deployment, "stand").start(first_session)
        assert eventually(lambda: _tokens(second_session) == ["lab/r/agents/recorder/stand"], timeout=5)
        started = time.monotonic()
        with pytest.raises(AgentError, match=r"recorder stand is live already: lab/r/agents/recorder/stand is held"):
            Exclusive(deployment, "stand").start(second_session)
        assert time.monotonic() - started >= 1.5
        closer = threading.Timer(0.5, first.close)
        closer.start()
        second = Exclusive(deployment, "stand").start(second_session)  # the first goes while the second waits
        closer.join()
        assert second.started
        second.close()
