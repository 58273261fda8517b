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

A building's deployment (``[[rooms]]``) runs the same way, room by room: the building router and
every room's router in this process (each room router linked to the building router, or to its
``router_links``, and retrying until they answer), then each room's agents connected to their own
room's router, the building's history store and context agent connected to the building router,
every room's events printed with the room's name; it stops in the same stages, then the room
routers, then the building router. Each child's log is ``<room>-<agent>.log`` in the deployment's
``var/log/`` (``--log-dir`` moves it).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from enum import IntEnum
from pathlib import Path
from typing import NamedTuple, TextIO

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
from roomsense.agents.runtime.deployment import load_building, locate_deployment
from roomsense.agents.runtime.launcher import Launcher
from roomsense.agents.runtime.router import router_links
from roomsense.protocol import messages as m
from roomsense.protocol.building import BUILDING_ROOM, Building, is_building
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.keys import Keys

from .command import Command, deployment_of
from .watch import LinePrinter
from .web import add_web_flags, web_child, web_missing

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
    PAGE = 4
    """the room's page (``roomsense web``): last, so that it shows the room stopping"""


STAGE_NAMES = {
    Stage.PRODUCERS: "the object agents and terminals",
    Stage.SERVERS: "the floor agents and the location server",
    Stage.CONTEXT: "the context agent",
    Stage.HISTORY: "the history store (it commits what it received before it exits)",
    Stage.PAGE: "the room's page",
}


BUILDING_STAGE_NAMES = {
    Stage.PRODUCERS: "the object agents and terminals",
    Stage.SERVERS: "the floor agents and the location servers",
    Stage.CONTEXT: "the context agents",
    Stage.HISTORY: "the history stores (they commit what they received before they exit)",
    Stage.PAGE: "the building's page",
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


def building_commands(
    building: Building,
    deployment_path: str,
    *,
    db: str | None,
    verbose: int,
    building_agent: bool,
) -> list[ChildCommand]:
    """Every child of a building, in start order, each named ``<room>-<agent>`` (``building-…`` for the
    building's own): the building's history store and context agent on the building router, then per
    room its context agent (and its own history store when it has one), floors, location server and
    terminals, and its objects, every one connected to its own room's router."""
    loud = ["-v"] * max(verbose, 1)

    def at(room: str, *words: str) -> list[str]:
        view = building.site_view() if room == BUILDING_ROOM else building.room(room)
        connect = [word for endpoint in view.zenoh.connect for word in ("--connect", endpoint)]
        return [*loud, *words, "--deployment", deployment_path, "--room", room, *connect]

    children: list[ChildCommand] = []
    if any(room.history is None for room in building.rooms):
        history = at(BUILDING_ROOM, "agent", "history", *(["--db", db] if db else []))
        children.append(ChildCommand(f"{BUILDING_ROOM}-history", history, Stage.HISTORY))
    if building_agent:
        site = building.site_view()
        connect = [word for endpoint in site.zenoh.connect for word in ("--connect", endpoint)]
        command = [*loud, "agent", "building", "--deployment", deployment_path, *connect]
        children.append(ChildCommand(f"{BUILDING_ROOM}-context", command, Stage.CONTEXT))
    for room in building.rooms:
        children.append(ChildCommand(f"{room.id}-context", at(room.id, "agent", "context"), Stage.CONTEXT))
        if room.history is not None:
            children.append(ChildCommand(f"{room.id}-history", at(room.id, "agent", "history"), Stage.HISTORY))
    for room in building.rooms:
        for floor in room.floors:
            command = at(room.id, "agent", "floor", "--floor", floor.id)
            children.append(ChildCommand(f"{room.id}-floor-{floor.id}", command, Stage.SERVERS))
        if room.tag_grids:
            children.append(ChildCommand(f"{room.id}-location", at(room.id, "agent", "location"), Stage.SERVERS))
            if room.terminals:
                command = at(room.id, "agent", "location", "--terminal", "all")
                children.append(ChildCommand(f"{room.id}-terminals", command, Stage.PRODUCERS))
    for room in building.rooms:
        for obj in room.objects:
            command = at(room.id, "agent", "object", "--id", obj.id)
            children.append(ChildCommand(f"{room.id}-object-{obj.id}", command, Stage.PRODUCERS))
    return children


def has_command(path: tuple[str, ...]) -> bool:
    """Whether this roomsense has the command ``path`` (``("agent", "building")``), looked up at run time."""
    from roomsense.agents.cli import _discover  # the package is fully imported by the time a command runs

    return any(command.path == path for command in _discover())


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
    parser.add_argument(
        "--log-dir",
        help="where child agents' logs go (default: the deployment's var/log)",
    )
    parser.add_argument(
        "--grace",
        type=float,
        default=5.0,
        help="seconds each stage of children gets to stop before SIGKILL (default 5)",
    )
    add_web_flags(parser)


def _say(text: str) -> None:
    print("\n".join(f"[up] {line}" for line in text.splitlines()), flush=True)


def _run(args: argparse.Namespace) -> int:
    if is_building(locate_deployment(args.deployment).read_bytes()):
        return _run_building(args)
    deployment = deployment_of(args)
    if args.log_dir is None:  # each deployment's own: two rooms run from one folder never share a log
        args.log_dir = str(Path(deployment.root or ".") / "var" / "log")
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
        try:
            commands = child_commands(
                deployment,
                args.deployment,
                connect,
                kqml_port=args.kqml_port,
                db=args.db,
                verbose=getattr(args, "verbose", 0),
            )
            where = ["--deployment", args.deployment, *[word for e in connect for word in ("--connect", e)]]
            commands = [*commands, *_page(args, deployment, where, "web")]
            _run_children(args, session, keys, printer, launcher, commands, stop, STAGE_NAMES)
        finally:
            launcher.stop_all()
            if router is not None:
                _say("stopping the router")
            session.close()
    if printer.bad:
        print(f"[up] {printer.bad} payloads could not be decoded (see the log)", file=sys.stderr)
    _say("stopped")
    return 0


def _run_children(
    args: argparse.Namespace,
    session: zenoh.Session,
    keys: Keys,
    printer: LinePrinter | BuildingPrinter,
    launcher: Launcher,
    commands: Sequence[ChildCommand],
    stop: threading.Event,
    stage_names: dict[Stage, str],
) -> None:
    """Print the events of ``keys`` from ``session``, start the children, supervise them until ``stop`` (or the
    end of ``--duration``), then stop them stage by stage, the subscriptions last."""
    subscribers: list[zenoh.Subscriber] = []
    try:
        with SampleWorker(printer, name="up-printer") as worker, SampleWorker(printer.liveliness) as tokens:
            if not args.quiet:
                for key in (keys.context_events(), keys.object_events(), keys.floor_events()):
                    subscribers.append(session.declare_subscriber(key, worker))
                if args.poses:
                    subscribers.append(session.declare_subscriber(keys.object_pose(), worker))
                subscribers.append(session.liveliness().declare_subscriber(keys.agents_all(), tokens))
            for command in commands:
                child = launcher.start(command.name, command.args, stage=command.stage)
                _say(f"started {command.name} (pid {child.pid})")
            _say(f"logs in {Path(args.log_dir)}/; Ctrl-C stops everything")
            _supervise(launcher, stop, args.duration)
            _stop_in_order(launcher, stage_names)
            for subscriber in subscribers:
                subscriber.undeclare()
            subscribers.clear()
    finally:
        launcher.stop_all()
        for subscriber in subscribers:
            subscriber.undeclare()


def _page(args: argparse.Namespace, deployment: Deployment, where: list[str], name: str) -> list[ChildCommand]:
    """``roomsense web`` as the last child, its URL said; none with --no-web or ``[web] enabled = false``, or
    (said) without its extra."""
    if not deployment.web.enabled:
        return []
    page = web_child(args, deployment, where, verbose=getattr(args, "verbose", 0))
    if page is None:
        return []
    missing = web_missing()
    if missing is not None:
        _say(f"no live map: {missing} (--no-web says nothing)")
        return []
    command, url = page
    _say(f"the live map and time travel: {url} (--no-web leaves it out)")
    return [ChildCommand(name, command, Stage.PAGE)]


def _supervise(launcher: Launcher, stop: threading.Event, duration: float | None) -> None:
    """Restart children that exit (the launcher says so) until ``stop`` or the end of ``duration``."""
    ends_at = None if duration is None else time.monotonic() + duration
    while not stop.wait(0.2):
        if ends_at is not None and time.monotonic() >= ends_at:
            return
        launcher.check()


def _stop_in_order(launcher: Launcher, stage_names: dict[Stage, str] = STAGE_NAMES) -> None:
    """Each stage stops, and has exited (or was killed), before the next one is told to."""
    for stage in launcher.stages():
        names = [child.name for child in launcher.children if child.stage == stage and child.running()]
        if names:
            _say(f"stopping {stage_names[Stage(stage)]}: {', '.join(names)}")
            launcher.stop_stage(stage)
    launcher.stop_all()


class RoomLines:
    """Writes a room's lines to ``out``, the room's name before the subject (``12:00:01.250  smart-room/stand …``)."""

    CLOCK = len("00:00:00.000  ")

    def __init__(self, out: TextIO, room: str) -> None:
        self.out = out
        self.room = room

    def write(self, text: str) -> int:
        head, rest = text[: self.CLOCK], text[self.CLOCK :]
        if rest.startswith("agent "):
            line = f"{head}agent {self.room}/{rest[len('agent ') :]}"
        else:
            line = f"{head}{self.room}/{rest}"
        return self.out.write(line)

    def flush(self) -> None:
        self.out.flush()


class BuildingPrinter:
    """One :class:`LinePrinter` per room of a site, each sample printed by its room's (rooms appear as they speak)."""

    def __init__(self, site: str, *, poses: bool) -> None:
        self.keys = Keys.site_wide(site)
        self.poses = poses
        self.printers: dict[str, LinePrinter] = {}
        self._lock = threading.Lock()

    def _printer(self, key: str) -> LinePrinter:
        room = self.keys.room_of(key) or "?"
        with self._lock:
            printer = self.printers.get(room)
            if printer is None:
                show = None if self.poses else (lambda message: not isinstance(message, m.Pose))
                printer = self.printers[room] = LinePrinter(RoomLines(sys.stdout, room), show=show)
            return printer

    def __call__(self, sample: zenoh.Sample) -> None:
        self._printer(str(sample.key_expr))(sample)

    def liveliness(self, sample: zenoh.Sample) -> None:
        self._printer(str(sample.key_expr)).liveliness(sample)

    @property
    def bad(self) -> int:
        with self._lock:
            return sum(printer.bad for printer in self.printers.values())


class Routers:
    """A building's routers in this process: the building router first, then each room's; closed rooms first."""

    def __init__(self) -> None:
        self.opened: list[tuple[str, zenoh.Session]] = []
        """(room id, its router) in open order; the building router's room id is ``building``."""

    def open(self, building: Building) -> zenoh.Session:
        """Open every router (saying each, with its links); returns the building router's session."""
        site = building.site_view()
        router = open_router(site)
        self.opened.append((BUILDING_ROOM, router))
        _say(f"building router {router.zid()} on {', '.join(router_endpoints(site))}")
        for room in building.rooms:
            view = building.room(room.id)
            room_router = open_router(view)
            self.opened.append((room.id, room_router))
            links = router_links(view)
            linked = f", linked to {', '.join(links)}" if links else ", linked to no other router"
            _say(f"room {room.id}: router {room_router.zid()} on {', '.join(router_endpoints(view))}{linked}")
            if not links:
                _say(f"room {room.id}'s router links to no router: its events are not printed here")
        return router

    def close(self) -> None:
        """Close the room routers, then the building router, saying so."""
        rooms = [room for room, _ in self.opened if room != BUILDING_ROOM]
        if rooms:
            _say(f"stopping the room routers: {', '.join(rooms)}")
        while self.opened:
            room, router = self.opened.pop()
            if room == BUILDING_ROOM:
                _say("stopping the building router")
            router.close()


def _refuse_for_buildings(args: argparse.Namespace, path: str) -> None:
    for flag, value, why in (
        ("--listen", args.listen, "every router listens where the deployment's router_listen says"),
        ("--connect", args.connect, "every agent connects to its own room's router (rooms.connect or router_listen)"),
        ("--kqml-port", args.kqml_port, "every room has its KQML port in [rooms.kqml], the building in [kqml]"),
    ):
        if value:
            raise UsageError(
                f"{flag} is for a single room; {path} is a building: {why}. Change it in its deployment.toml "
                "(or run one room's agents with `roomsense agent … -d DEPLOYMENT --room ROOM`)"
            )


def _run_building(args: argparse.Namespace) -> int:
    building = load_building(args.deployment)
    _refuse_for_buildings(args, args.deployment)
    args.log_dir = args.log_dir or str(Path(building.root) / "var" / "log")
    building_agent = has_command(("agent", "building"))
    stop = threading.Event()
    with stop_on_signals(stop):
        routers = Routers()
        printer = BuildingPrinter(building.site, poses=args.poses)
        launcher = Launcher(log_dir=args.log_dir, grace_s=args.grace, say=_say)
        try:
            session = routers.open(building)
            if not building_agent:
                _say(
                    "this roomsense has no `roomsense agent building`: the building's context "
                    f"({building.site}/{BUILDING_ROOM}/context/**) is not started"
                )
            commands = building_commands(
                building,
                args.deployment,
                db=args.db,
                verbose=getattr(args, "verbose", 0),
                building_agent=building_agent,
            )
            site = building.site_view()
            where = ["--deployment", args.deployment, *[word for e in site.zenoh.connect for word in ("--connect", e)]]
            commands = [*commands, *_page(args, site, where, f"{BUILDING_ROOM}-web")]
            keys = Keys.site_wide(building.site)
            _run_children(args, session, keys, printer, launcher, commands, stop, BUILDING_STAGE_NAMES)
        finally:
            launcher.stop_all()
            routers.close()
    if printer.bad:
        print(f"[up] {printer.bad} payloads could not be decoded (see the log)", file=sys.stderr)
    _say("stopped")
    return 0


COMMANDS = [
    Command(
        path=("up",),
        help="run the whole room (or building): routers, context agents, history store and one agent per object",
        configure=_configure,
        run=_run,
        examples=("roomsense up deployments/smart-room", "roomsense up deployments/building --duration 60"),
    )
]
