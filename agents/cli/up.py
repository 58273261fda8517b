"""``roomsense up DEPLOYMENT``: the whole room in one command.

Starts the Zenoh router in this process, then the context agent, the
history store and one object agent per object (simulated readers following
the objects' scripted motion), each as a supervised child process, and prints
the room's context events as they happen. Ctrl-C or SIGTERM stops everything:
children are terminated (then killed after a grace period) and none outlives
this process, even if it is killed with SIGKILL (see :mod:`roomsense.agents.runtime.launcher`).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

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
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.runtime.launcher import Launcher
from roomsense.protocol import messages as m
from roomsense.protocol.deployment import Deployment

from .command import Command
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


def child_commands(
    deployment: Deployment,
    deployment_path: str,
    connect: Sequence[str],
    *,
    kqml_port: int | None,
    db: str | None,
    verbose: int,
) -> list[tuple[str, list[str]]]:
    """``(name, roomsense args)`` of every child agent, in start order.

    The context agent (with the KQML server) and the history store first, then one
    agent per mobile object, per floor, and the location server with its terminals
    when the deployment has tag grids.
    """
    base = ["--deployment", deployment_path]
    for endpoint in connect:
        base += ["--connect", endpoint]
    loud = ["-v"] * max(verbose, 1)
    kqml = ["--kqml", f"{deployment.kqml.host}:{kqml_port}"] if kqml_port is not None else []
    children: list[tuple[str, list[str]]] = [
        ("context", [*loud, "agent", "context", *base, *kqml]),
        ("history", [*loud, "agent", "history", *base, *(["--db", db] if db else [])]),
    ]
    for obj in deployment.objects:
        children.append((f"object-{obj.id}", [*loud, "agent", "object", *base, "--id", obj.id]))
    for floor in deployment.floors:
        children.append((f"floor-{floor.id}", [*loud, "agent", "floor", *base, "--floor", floor.id]))
    if deployment.tag_grids:
        children.append(("location", [*loud, "agent", "location", *base]))
        if deployment.terminals:
            children.append(("terminals", [*loud, "agent", "location", *base, "--terminal", "all"]))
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
    parser.add_argument("--grace", type=float, default=5.0, help="seconds children get to stop before SIGKILL")


def _say(text: str) -> None:
    print(f"[up] {text}", flush=True)


def _run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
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
        launcher = Launcher(log_dir=args.log_dir, grace_s=args.grace)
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
                for name, child_args in child_commands(
                    deployment, args.deployment, connect, kqml_port=args.kqml_port, db=args.db, verbose=verbose
                ):
                    child = launcher.start(name, child_args)
                    _say(f"started {name} (pid {child.pid})")
                _say(f"logs in {Path(args.log_dir)}/; Ctrl-C stops everything")
                _supervise(launcher, stop, args.duration)
                _say("stopping")
                launcher.stop_all()
                for subscriber in subscribers:
                    subscriber.undeclare()
                subscribers.clear()
        finally:
            launcher.stop_all()
            for subscriber in subscribers:
                subscriber.undeclare()
            session.close()
    if printer.bad:
        print(f"[up] {printer.bad} payloads could not be decoded (see the log)", file=sys.stderr)
    _say("stopped")
    return 0


def _supervise(launcher: Launcher, stop: threading.Event, duration: float | None) -> None:
    ends_at = None if duration is None else time.monotonic() + duration
    while not stop.wait(0.2):
        if ends_at is not None and time.monotonic() >= ends_at:
            return
        for child, status in launcher.check():
            _say(f"{child.name} (pid {child.pid}) exited with status {status}; see {child.log_path}")


COMMANDS = [
    Command(
        path=("up",),
        help="run the whole room: router, context agent, history store and one agent per object",
        configure=_configure,
        run=_run,
    )
]
