"""A building: does a room stay as fast as rooms are added, and what does a building subscriber pay per hop?

    .venv/bin/python bench/building.py                      # 1, 3 and 6 rooms of 50 objects at 10 Hz
    .venv/bin/python bench/building.py --rooms 1,6 --objects 50 --seconds 10
    .venv/bin/python bench/building.py --quick              # 1 and 2 rooms of 5 objects, short runs

The building is Zenoh's own federation on loopback: a building router and one router per room,
each room router linked to the building router by ``router_connect`` (all in this process, on
Zenoh's threads). Every room has its own context agent (a process of its own, on the room's
router) and ``--objects`` object agents in a publisher process (every object a SimulatedObject,
estimator and ObjectAgent with its publishers, token and state queryable, as ``roomsense agent
object`` runs them; see bench/pipeline.py), all connected to their own room's router.

Two subscribers take room 0's poses: one on room 0's router (the room's own apps) and one on the
building router (a building app: publisher -> room router -> building router -> subscriber). A
sample's latency is its arrival minus the pose's ``time`` (the scan's HLC stamp, before the readers
are read). The hop's cost is the building subscriber's p50 minus the room subscriber's, in the same
run, for the same samples. The first second of each run is discarded; the machine is shared, so
read the ratios of one run.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import msgspec
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pipeline import DEPLOYMENT, WARMUP_S, bench_objects, free_port, publisher, subscriber

SITE_ROOM = "room-{}"


def room_deployment(index: int, objects_per_room: int):  # type: ignore[no-untyped-def]
    """The smart room as room ``index`` of the building, with the publisher's generated objects."""
    from roomsense.agents.runtime import load_deployment

    base = load_deployment(DEPLOYMENT)
    objects = tuple(bench_objects(base, 0, objects_per_room))
    return msgspec.structs.replace(base, room=SITE_ROOM.format(index), objects=objects)


def context_process(index: int, objects_per_room: int, endpoint: str, ready, stop) -> None:  # type: ignore[no-untyped-def]
    """A room's context agent on its router, until ``stop``."""
    import threading

    from roomsense.agents.context.agent import ContextAgent
    from roomsense.agents.runtime import open_session

    deployment = room_deployment(index, objects_per_room)
    with open_session(deployment, connect=[endpoint]) as session:
        agent = ContextAgent(deployment).start(session)
        done = threading.Event()
        loop = threading.Thread(target=agent.run, args=(done,), daemon=True)
        loop.start()
        ready.put(("context", index))
        stop.wait()
        done.set()
        loop.join(10)
        agent.close()


def run(rooms: int, objects: int, hz: float, seconds: float, warmup_s: float = WARMUP_S) -> dict[str, float]:
    from roomsense.agents.runtime import load_deployment, open_router

    ctx = mp.get_context("spawn")
    base = load_deployment(DEPLOYMENT)
    building = f"tcp/127.0.0.1:{free_port()}"
    endpoints = [f"tcp/127.0.0.1:{free_port()}" for _ in range(rooms)]
    room_zenoh = msgspec.structs.replace(base.zenoh, router_connect=(building,))
    room_routers = []
    with open_router(listen=[building]):
        for endpoint in endpoints:
            room_routers.append(open_router(msgspec.structs.replace(base, zenoh=room_zenoh), listen=[endpoint]))
        try:
            return _measure(ctx, rooms, objects, hz, seconds, warmup_s, building, endpoints)
        finally:
            for router in room_routers:
                router.close()


def _measure(ctx, rooms, objects, hz, seconds, warmup_s, building, endpoints) -> dict[str, float]:  # type: ignore[no-untyped-def]
    start, stop = ctx.Event(), ctx.Event()
    ready, results = ctx.Queue(), ctx.Queue()
    heard = {"room": ctx.Queue(), "building": ctx.Queue()}  # one queue each: which subscriber answered is known
    room0 = f"{base_site()}/{SITE_ROOM.format(0)}"
    watchers = [
        ctx.Process(target=subscriber, args=(["w00"], endpoint, room0, warmup_s, stop, ready, heard[where]))
        for where, endpoint in (("room", endpoints[0]), ("building", building))
    ]
    contexts = [
        ctx.Process(target=context_process, args=(i, objects, endpoint, ready, stop))
        for i, endpoint in enumerate(endpoints)
    ]
    publishers = [
        ctx.Process(
            target=publisher,
            args=(0, objects, hz, seconds, endpoint, start, ready, results, SITE_ROOM.format(i)),
        )
        for i, endpoint in enumerate(endpoints)
    ]
    processes = watchers + contexts + publishers
    for process in processes:
        process.start()
    for _ in processes:
        ready.get(timeout=180)
    time.sleep(1.0)  # routes through the building router settle
    start.set()
    scans = 0
    for _ in publishers:
        _kind, _who, n, _cpu = results.get(timeout=seconds + 180)
        scans += n
    time.sleep(0.5)  # the last samples arrive
    stop.set()
    latency = {}
    for where, queue in heard.items():
        _kind, _groups, _n, latencies = queue.get(timeout=120)
        latency[where] = latencies * 1000.0
    for process in processes:
        process.join(30)
    room_lat, building_lat = latency["room"], latency["building"]
    return {
        "rooms": rooms,
        "objects": rooms * objects,
        "rate": scans / seconds,
        "room_p50": float(np.percentile(room_lat, 50)),
        "room_p99": float(np.percentile(room_lat, 99)),
        "building_p50": float(np.percentile(building_lat, 50)),
        "building_p99": float(np.percentile(building_lat, 99)),
    }


def base_site() -> str:
    from roomsense.agents.runtime import load_deployment

    return load_deployment(DEPLOYMENT).site


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rooms", default="1,3,6", help="comma-separated room counts (default 1,3,6)")
    parser.add_argument("--objects", type=int, default=50, help="objects per room (default 50)")
    parser.add_argument("--hz", type=float, default=10.0, help="scan rate per object (default 10)")
    parser.add_argument("--seconds", type=float, default=6.0, help="measured run length per room count")
    parser.add_argument("--repeat", type=int, default=1, help="runs per room count; medians of the runs are shown")
    parser.add_argument("--quick", action="store_true", help="1 and 2 rooms of 5 objects, 1.5 s runs")
    args = parser.parse_args()
    warmup_s = WARMUP_S
    if args.quick:
        args.rooms, args.objects, args.seconds, args.repeat, warmup_s = "1,2", 5, 1.5, 1, 0.5
    counts = [int(c) for c in args.rooms.split(",")]
    print(f"# building: {args.objects} objects per room at {args.hz:g} Hz, {args.seconds:g} s per run")
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, python {sys.version.split()[0]}")
    print(
        f"{'rooms':>5} {'objects':>7} {'poses/s':>8} {'room p50':>8} {'room p99':>8}"
        f" {'bldg p50':>8} {'bldg p99':>8} {'hop p50':>7} {'room p50 ratio':>14}"
    )
    baseline = None
    for rooms in counts:
        runs = [run(rooms, args.objects, args.hz, args.seconds, warmup_s) for _ in range(args.repeat)]
        row = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
        baseline = baseline or row
        print(
            f"{rooms:>5} {int(row['objects']):>7} {row['rate']:>8.0f} {row['room_p50']:>8.3f} {row['room_p99']:>8.3f}"
            f" {row['building_p50']:>8.3f} {row['building_p99']:>8.3f}"
            f" {row['building_p50'] - row['room_p50']:>7.3f} {row['room_p50'] / baseline['room_p50']:>14.2f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
