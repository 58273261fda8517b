"""``roomsense up DEPLOYMENT``: the whole room in one command.

Starts the Zenoh router in this process, then the context agent, the
history store and one object agent per object (simulated readers following
the objects' scripted motion), each as a supervised child process, and prints
the room's context events as they happen. A child that exits is restarted
(said, with its exit status); one that keeps failing is given up (said, with
its last log lines).

Ctrl-C or SIGTERM stops the room in the order that loses nothing: the object
agents (and terminals) first, then the floor agents and the location server,
then the context agent, then the history store, which commits everything it
received before it exits, and the router last. Each stage gets ``--grace``
seconds before what is left of it is killed (said). No child outlives this
process, even if it is killed with SIGKILL (see :mod:`roomsense.agents.runtime.launcher`).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from enum import IntEnum
from pathlib import Path
from typing import NamedTuple

import zenoh

from roomsense.agents.runtime import (
    SampleWorker,
    UsageError,
    open_router,
    open_session,
    parse_host_port,
    router_endpoints,
    stop_on_signals,
)
from roomsense.agents.runtime.launcher import Launcher
from roomsense.protocol import messages as m
from roomsense.protocol.deployment import Deployment

from .command import Command, deployment_of
from .watch import LinePrinter

DEFAULT_DEPLOYMENT = "deployments/smart-room"


def connectable(endpoint: str) -> str:
    """The endpoint a local client connects to for a listen endpoint (``0.0.0.0`` → ``127.0.0.1``)."""
    proto, sep, address = endpoint.partition("/")
    if not sep:
        raise UsageError(f"listen endpoint {endpoint!r} must be '<proto>/<host>:<port>' with a fixed port")
    host, port = parse_host_port(address, what=f"listen endpoint {endpoint!r}: the address")
    if host in ("0.0.0.0", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


class Stage(IntEnum):
    """When a child stops: producers first, the history store last (it stores what the others sent)."""

    PRODUCERS = 0
    """object agents and terminals"""
    SERVERS = 1
    """floor agents and the location server"""
    CONTEXT = 2
    HISTORY = 3


STAGE_NAMES = {
    Stage.PRODUCERS: "the object agents and terminals",
    Stage.SERVERS: "the floor agents and the location server",
    Stage.CONTEXT: "the context agent",
    Stage.HISTORY: "the history store (it commits what it received before it exits)",
}


class ChildCommand(NamedTuple):
    name: str
    args: list[str]
    """``roomsense`` arguments"""
    stage: Stage


def child_commands(
    deployment: Deployment,
    deployment_path: str,
    connect: Sequence[str],
    *,
    kqml_port: int | None,
    db: str | None,
    verbose: int,
) -> list[ChildCommand]:
    """Every child agent, in start order, with the stage it stops in.

    The context agent (with the KQML server) and the history store first, then one
    agent per mobile object, per floor, and the location server with its terminals
    when the deployment has tag grids.
    """
    base = ["--deployment", deployment_path]
    for endpoint in connect:
        base += ["--connect", endpoint]
    loud = ["-v"] * max(verbose, 1)
    kqml = ["--kqml", f"{deployment.kqml.host}:{kqml_port}"] if kqml_port is not None else []
    children = [
        ChildCommand("context", [*loud, "agent", "context", *base, *kqml], Stage.CONTEXT),
        ChildCommand("history", [*loud, "agent", "history", *base, *(["--db", db] if db else [])], Stage.HISTORY),
    ]
    for obj in deployment.objects:
        children.append(
            ChildCommand(f"object-{obj.id}", [*loud, "agent", "object", *base, "--id", obj.id], Stage.PRODUCERS)
        )
    for floor in deployment.floors:
        children.append(
            ChildCommand(f"floor-{floor.id}", [*loud, "agent", "floor", *base, "--floor", floor.id], Stage.SERVERS)
        )
    if deployment.tag_grids:
        children.append(ChildCommand("location", [*loud, "agent", "location", *base], Stage.SERVERS))
        if deployment.terminals:
            terminals = [*loud, "agent", "location", *base, "--terminal", "all"]
            children.append(ChildCommand("terminals", terminals, Stage.PRODUCERS))
    return children


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "deployment", nargs="?", default=DEFAULT_DEPLOYMENT, help=f"deployment folder (default {DEFAULT_DEPLOYMENT})"
    )
    parser.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", help="the router's listen endpoint")
    parser.add_argument(
        "--connect", "-e", action="append", metavar="ENDPOINT", help="use this running router instead of starting one"
    )
    parser.add_argument("--kqml-port", type=int, help="the context agent's KQML port (default: the deployment's)")
    parser.add_argument("--db", help="history database URL (default: the deployment's, in the deployment's var/)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--quiet", "-q", action="store_true", help="do not print events")
    parser.add_argument("--poses", action="store_true", help="print pose samples too")
    parser.add_argument("--log-dir", default="var/log", help="where child agents' logs go (default var/log)")
    parser.add_argument(
        "--grace",
        type=float,
        default=5.0,
        help="seconds each stage of children gets to stop before SIGKILL (default 5)",
    )


def _say(text: str) -> None:
    print("\n".join(f"[up] {line}" for line in text.splitlines()), flush=True)


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    keys = deployment.keys
    stop = threading.Event()
    with stop_on_signals(stop):
        router: zenoh.Session | None = None
        if args.connect:
            connect = list(args.connect)
        else:
            listen = router_endpoints(deployment, listen=args.listen)
            connect = [connectable(endpoint) for endpoint in listen]
            router = open_router(deployment, listen=listen)
            _say(f"zenoh router on {', '.join(listen)}")
        session = router if router is not None else open_session(deployment, connect=connect)
        printer = LinePrinter(show=None if args.poses else (lambda message: not isinstance(message, m.Pose)))
        launcher = Launcher(log_dir=args.log_dir, grace_s=args.grace, say=_say)
        subscribers: list[zenoh.Subscriber] = []
        try:
            with SampleWorker(printer, name="up-printer") as worker, SampleWorker(printer.liveliness) as tokens:
                if not args.quiet:
                    for key in (keys.context_events(), keys.object_events(), keys.floor_events()):
                        subscribers.append(session.declare_subscriber(key, worker))
                    if args.poses:
                        subscribers.append(session.declare_subscriber(keys.object_pose(), worker))
                    subscribers.append(session.liveliness().declare_subscriber(keys.agents_all(), tokens))
                verbose = getattr(args, "verbose", 0)
                for command in child_commands(
                    deployment, args.deployment, connect, kqml_port=args.kqml_port, db=args.db, verbose=verbose
                ):
                    child = launcher.start(command.name, command.args, stage=command.stage)
                    _say(f"started {command.name} (pid {child.pid})")
                _say(f"logs in {Path(args.log_dir)}/; Ctrl-C stops everything")
                _supervise(launcher, stop, args.duration)
                _stop_in_order(launcher)
                for subscriber in subscribers:
                    subscriber.undeclare()
                subscribers.clear()
        finally:
            launcher.stop_all()
            for subscriber in subscribers:
                subscriber.undeclare()
            if router is not None:
                _say("stopping the router")
            session.close()
    if printer.bad:
        print(f"[up] {printer.bad} payloads could not be decoded (see the log)", file=sys.stderr)
    _say("stopped")
    return 0


def _supervise(launcher: Launcher, stop: threading.Event, duration: float | None) -> None:
    """Restart children that exit (the launcher says so) until ``stop`` or the end of ``duration``."""
    ends_at = None if duration is None else time.monotonic() + duration
    while not stop.wait(0.2):
        if ends_at is not None and time.monotonic() >= ends_at:
            return
        launcher.check()


def _stop_in_order(launcher: Launcher) -> None:
    """Each stage stops, and has exited (or was killed), before the next one is told to."""
    for stage in launcher.stages():
        names = [child.name for child in launcher.children if child.stage == stage and child.running()]
        if names:
            _say(f"stopping {STAGE_NAMES[Stage(stage)]}: {', '.join(names)}")
            launcher.stop_stage(stage)
    launcher.stop_all()


COMMANDS = [
    Command(
        path=("up",),
        help="run the whole room: router, context agent, history store and one agent per object",
        configure=_configure,
        run=_run,
    )
]
