"""``roomsense kqml '(subscribe …)'`` prints on across a ``kill -9`` and restart of the context agent."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from pathlib import Path

import zenoh

from roomsense.agents.runtime import load_deployment, open_session

from ...support.network import free_port
from ...support.processes import kill_if_running, start_logged
from ...support.rooms import write_deployment, zoned_room
from ...support.scripted import ScriptedObject
from ...support.waiting import wait_for


class Subscriber:
    """``roomsense kqml`` as a process, its stdout and stderr collected line by line."""

    def __init__(self, port: int, message: str, *options: str) -> None:
        self.out: list[str] = []
        self.err: list[str] = []
        self.process = subprocess.Popen(
            [sys.executable, "-m", "roomsense.agents", "kqml", "--port", str(port), *options, message],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert self.process.stdout is not None and self.process.stderr is not None
        for stream, lines in ((self.process.stdout, self.out), (self.process.stderr, self.err)):
            threading.Thread(target=self._collect, args=(stream, lines), daemon=True).start()

    @staticmethod
    def _collect(stream: object, lines: list[str]) -> None:
        for line in stream:
            lines.append(line.rstrip("\n"))

    def printed(self, text: str) -> bool:
        return any(text in line for line in list(self.out))

    def said(self, text: str) -> bool:
        return any(text in line for line in list(self.err))

    def output(self) -> str:
        return "stdout:\n" + "\n".join(self.out) + "\nstderr:\n" + "\n".join(self.err)


def test_a_subscription_survives_kill_9_and_restart_of_the_context_agent(tmp_path: Path, zenoh_endpoint: str) -> None:
    folder = write_deployment(tmp_path / "room", zoned_room("kqml-restart").format(endpoint=zenoh_endpoint))
    deployment = load_deployment(folder)
    port = free_port()
    log = tmp_path / "context.log"

    def start_context() -> subprocess.Popen[bytes]:
        return start_logged(log, "-v", "agent", "context", "-d", str(folder), "--kqml", f"127.0.0.1:{port}")

    def serving(times: int) -> bool:
        return log.exists() and log.read_text().count(f"KQML served on 127.0.0.1:{port}") >= times

    session: zenoh.Session = open_session(deployment)
    obj = ScriptedObject(session, deployment, "a")
    context = start_context()
    subscriber: Subscriber | None = None
    try:
        wait_for(lambda: serving(1), timeout=30.0, what="the context agent's facilitator")
        obj.place(10.0, 10.0, heading=0.0)
        subscriber = Subscriber(port, "(subscribe :content (ask-one :content (pose a ?x ?y ?h)))")
        sub = subscriber
        wait_for(lambda: sub.printed("(pose a 10.0 10.0 0.0)"), timeout=30.0, what=f"the first answer\n{sub.output()}")

        context.send_signal(signal.SIGKILL)
        assert context.wait(10) == -signal.SIGKILL
        wait_for(lambda: sub.said("lost ("), timeout=10.0, what=f"the loss said on stderr\n{sub.output()}")
        assert sub.said("; reconnecting for up to 60 s")
        obj.place(20.0, 20.0, heading=90.0)  # while no context agent runs

        context = start_context()
        wait_for(lambda: serving(2), timeout=30.0, what="the restarted facilitator")
        wait_for(lambda: sub.printed("(pose a 20.0 20.0 90.0)"), timeout=10.0, what=f"resubscribed\n{sub.output()}")
        assert sub.said("; resubscribed 1 subscription"), sub.output()
        obj.place(30.0, 30.0, heading=180.0)
        wait_for(lambda: sub.printed("(pose a 30.0 30.0 180.0)"), timeout=10.0, what=f"updates go on\n{sub.output()}")
        assert sub.process.poll() is None, "it never stopped on its own"

        sub.process.send_signal(signal.SIGINT)
        assert sub.process.wait(10) == 130, "told to stop: non-zero"
    finally:
        if subscriber is not None:
            kill_if_running(subscriber.process)
        kill_if_running(context)
        obj.close()
        session.close()


def test_the_subscriber_exits_1_when_the_facilitator_does_not_come_back(tmp_path: Path, zenoh_endpoint: str) -> None:
    folder = write_deployment(tmp_path / "room", zoned_room("kqml-gone").format(endpoint=zenoh_endpoint))
    port = free_port()
    log = tmp_path / "context.log"
    context = start_logged(log, "-v", "agent", "context", "-d", str(folder), "--kqml", f"127.0.0.1:{port}")
    subscriber: Subscriber | None = None
    try:
        wait_for(lambda: log.exists() and "KQML served on" in log.read_text(), timeout=30.0, what="the facilitator")
        subscriber = Subscriber(port, "(subscribe :content (ask-one :content (pose a ?x ?y ?h)))", "--reconnect", "1")
        sub = subscriber
        wait_for(lambda: sub.printed("(sorry "), timeout=30.0, what=f"the answer now: a has no pose\n{sub.output()}")
        context.send_signal(signal.SIGKILL)
        assert sub.process.wait(30) == 1, sub.output()
    finally:
        if subscriber is not None:
            kill_if_running(subscriber.process)
        kill_if_running(context)
    assert sub.said("; reconnecting for up to 1 s"), sub.output()
    assert sub.said("and not back within 1 s: cannot connect to 127.0.0.1:"), sub.output()
