"""``roomsense floor …``: the latency plan, the student registry, per-child reports, simulated masters."""

from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.floor.agent import find_floor
from roomsense.agents.floor.registry import StudentRegistry, registry_path, student_id_for
from roomsense.agents.floor.sim import SimMaster, simulated_master, walking_world
from roomsense.agents.runtime import UsageError, open_session, run_until_signal
from roomsense.protocol import codec
from roomsense.protocol.floor.latency import T_PC_SERIAL_COMM_MS, T_READER_MS, LatencyModel, split_tiles
from roomsense.protocol.floor.visits import TileVisits, tile_visits
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import FloorEvent, PlayerEntered, PlayerLeft

from .command import Command, add_zenoh_flags, deployment_of, zenoh_overrides

DEFAULT_DEPLOYMENT = "deployments/e-playground"

# ---------------------------------------------------------------- plan


def _configure_plan(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--tiles", "-n", type=int, required=True, help="number of tiles N")
    parser.add_argument("--baud", type=float, required=True, help="UART baud rate R1 (bit/s)")
    parser.add_argument("--spi", type=float, default=2_000_000.0, help="SPI rate R2 (bit/s, default 2 Mbps)")
    parser.add_argument("--air", type=float, default=2_000_000.0, help="nRF24L01 air rate (bit/s, default 2 Mbps)")
    parser.add_argument("--w", type=int, default=13, help="payload bytes per answer W (default 13)")
    parser.add_argument(
        "--t-pc", type=float, default=T_PC_SERIAL_COMM_MS, help="PC serial overhead per tile, ms (default 2.947)"
    )
    parser.add_argument("--t-reader", type=float, default=T_READER_MS, help="reader decode time, ms (default 100)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def plan(args: argparse.Namespace) -> dict[str, object]:
    model = LatencyModel(
        baud=args.baud, spi_bps=args.spi, air_bps=args.air, w=args.w, t_pc_ms=args.t_pc, t_reader_ms=args.t_reader
    )
    masters = model.masters_needed(args.tiles)
    runs = split_tiles(args.tiles, masters)
    return {
        "tiles": args.tiles,
        "t_scan_one_tile_ms": round(model.t_scan_one_tile, 6),
        "t_scan_one_tile_mod_ms": round(model.t_scan_one_tile_mod, 6),
        "t_scan_ms": round(model.t_scan(args.tiles), 6),
        "t_scan_mod_ms": round(model.t_scan_mod(args.tiles), 6),
        "t_reader_ms": model.t_reader_ms,
        "masters": masters,
        "tiles_per_master": model.tiles_per_master(),
        "t_cycle_mod_ms": round(model.t_cycle_mod([len(run) for run in runs]), 6),
        "split": [[run[0], run[-1]] for run in runs],
    }


def _run_plan(args: argparse.Namespace) -> int:
    result = plan(args)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"tiles N                     {result['tiles']}")
    print(f"T_scan-one-tile   (eq. 7)   {result['t_scan_one_tile_ms']:.3f} ms")
    print(f"T_scan-one-tile-mod (eq. 9) {result['t_scan_one_tile_mod_ms']:.3f} ms")
    print(f"T_scan            (eq. 8)   {result['t_scan_ms']:.3f} ms")
    print(f"T_scan-mod        (eq. 10)  {result['t_scan_mod_ms']:.3f} ms")
    print(f"T_reader          (eq. 1)   {result['t_reader_ms']:.3f} ms")
    split = ", ".join(f"{a}-{b}" for a, b in result["split"])  # type: ignore[attr-defined]
    print(
        f"masters needed              {result['masters']} (at most {result['tiles_per_master']} tiles each; "
        f"tiles {split}; cycle {result['t_cycle_mod_ms']:.3f} ms)"
    )
    return 0


# ---------------------------------------------------------------- students


def _add_db_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", help="registry file (default: the floor's students_db, in the deployment's folder)")
    parser.add_argument("--deployment", "-d", default=DEFAULT_DEPLOYMENT, help=f"default: {DEFAULT_DEPLOYMENT}")
    parser.add_argument("--floor", "-f", help="floor id (default: the deployment's first floor)")


def _registry(args: argparse.Namespace) -> StudentRegistry:
    if args.db:
        return StudentRegistry(Path(args.db))
    deployment = deployment_of(args)
    return StudentRegistry(registry_path(deployment, find_floor(deployment, args.floor)))


def _configure_add(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--name", required=True, help="the child's name")
    parser.add_argument("--tag", action="append", required=True, help="a tag ID (10 hex digits); repeat for two feet")
    parser.add_argument("--class", dest="class_name", default="", help="the child's class")
    parser.add_argument("--id", help="player id in events (default: from the name)")
    _add_db_flags(parser)


def _run_add(args: argparse.Namespace) -> int:
    with _registry(args) as registry:
        student = registry.add(args.id or student_id_for(args.name), args.name, args.tag, args.class_name)
    print(f"{student.id}\t{student.name}\t{student.class_name}\t{','.join(student.tags)}")
    return 0


def _configure_list(parser: argparse.ArgumentParser) -> None:
    _add_db_flags(parser)
    parser.add_argument("--json", action="store_true", help="print a JSON array")


def _run_list(args: argparse.Namespace) -> int:
    with _registry(args) as registry:
        students = registry.list()
    if args.json:
        print(json.dumps([{"id": s.id, "name": s.name, "class": s.class_name, "tags": list(s.tags)} for s in students]))
        return 0
    for s in students:
        print(f"{s.id}\t{s.name}\t{s.class_name}\t{','.join(s.tags)}")
    return 0


def _configure_remove(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("key", help="a student id (removes the child) or a tag ID (removes that tag)")
    _add_db_flags(parser)


def _run_remove(args: argparse.Namespace) -> int:
    with _registry(args) as registry:
        removed = registry.remove(args.key)
    if removed is None:
        raise UsageError(f"no student or tag {args.key!r} in the registry")
    print(f"removed {removed.id}\t{','.join(removed.tags)}")
    return 0


def _configure_report(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("student", help="a student id")
    parser.add_argument("--time", default="[now(-1d)..]", help="zenoh time range (default: [now(-1d)..])")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the history store")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    _add_db_flags(parser)
    add_zenoh_flags(parser)


def student_report(session: zenoh.Session, keys: Keys, student: str, time_range: str, timeout: float) -> dict[str, Any]:
    """Tiles visited and time on tiles for ``student``, from the history store's queryable."""
    selector = f"{keys.history('objects', student, 'events')}?stream=floor;_time={time_range}"
    events: list[PlayerEntered | PlayerLeft] = []
    errors: list[str] = []
    for reply in session.get(selector, timeout=timeout):
        if reply.ok is None:
            errors.append(reply.err.payload.to_string() if reply.err is not None else "error reply")
            continue
        events.extend(codec.decode(reply.ok.payload.to_bytes(), list[FloorEvent]))
    if errors and not events:
        raise UsageError(f"history store: {'; '.join(errors)}")
    return tile_visits(events).get(student, TileVisits(student)).as_dict()


def _run_report(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    with open_session(deployment, **zenoh_overrides(args)) as session:
        report = student_report(session, deployment.keys, args.student, args.time, args.timeout)
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"{report['player']}: {report['steps']} steps on {len(report['tiles_visited'])} tiles, "
        f"{report['total_seconds']:.1f} s on the floor"
    )
    for tile, seconds in report["seconds_on_tile"].items():
        print(f"  tile {tile:>3}: {report['visits'].get(tile, 0)} visits, {seconds:.1f} s")
    return 0


# ---------------------------------------------------------------- simulate


def _configure_simulate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--deployment", "-d", default=DEFAULT_DEPLOYMENT, help=f"default: {DEFAULT_DEPLOYMENT}")
    parser.add_argument("--floor", "-f", help="floor id (default: the deployment's first floor)")
    parser.add_argument(
        "--link-dir", default="/tmp/roomsense-floor", help="where the stable pty symlinks go (<dir>/<floor>-<master>)"
    )
    parser.add_argument("--error-rate", type=float, help="share of wireless error frames (default: the floor's sim)")


def _run_simulate(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    floor = find_floor(deployment, args.floor)
    world = walking_world(floor)
    link_dir = Path(args.link_dir).absolute()
    masters: list[SimMaster] = []
    try:
        for master in floor.masters:
            link = link_dir / f"{floor.id}-{master.id}"
            masters.append(simulated_master(floor, master, world, error_rate=args.error_rate, link=link))
            print(f"{master.id}=master://{masters[-1].path}", flush=True)
        print("simulated masters ready (pass them with --master ID=SPEC; Ctrl-C stops)", flush=True)
        run_until_signal(threading.Event())
    finally:
        for master_sim in masters:
            master_sim.close()
    return 0


COMMANDS = [
    Command(
        path=("floor", "plan"),
        help="the scan-latency model (eq. 7-10) and the masters a floor needs",
        configure=_configure_plan,
        run=_run_plan,
        group_help="interactive floors (E-Playground)",
    ),
    Command(
        path=("floor", "students", "add"),
        help="add a child and its tag(s)",
        configure=_configure_add,
        run=_run_add,
        group_help="the student registry: which child wears which tag",
    ),
    Command(path=("floor", "students", "list"), help="list the children", configure=_configure_list, run=_run_list),
    Command(
        path=("floor", "students", "remove"),
        help="remove a child (by id) or one tag",
        configure=_configure_remove,
        run=_run_remove,
    ),
    Command(
        path=("floor", "students", "report"),
        help="tiles visited and time on tiles for a child, from the history store",
        configure=_configure_report,
        run=_run_report,
    ),
    Command(
        path=("floor", "simulate"),
        help="run a floor's masters as simulated devices on ptys with stable symlinks",
        configure=_configure_simulate,
        run=_run_simulate,
    ),
]
