"""A building: does a room stay as fast as rooms are added, and what does a building subscriber pay per hop?

    .venv/bin/python bench/building.py                      # 1, 3 and 6 rooms of 50 objects at 10 Hz
    .venv/bin/python bench/building.py --rooms 1,6 --objects 50 --seconds 10
    .venv/bin/python bench/building.py --quick              # 1 and 2 rooms of 5 objects, short runs
    .venv/bin/python bench/building.py --handovers 40       # and 40 handovers of a walking object

Then, in the same run: handovers (an object agent walking between two rooms' carpets, both rooms'
context agents running; the time from its first pose under the new room's prefix to that room's
``object-entered-room``, both seen by one client of the building router), and the cost of TLS and
access control on a sample's latency as a ratio to plain TCP (bench/secure.py's measurement).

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

WALK_CARPET = """
[[rooms.carpets]]
id = "{id}"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 2
pads_n = 2
columns = 7
rows = 11
layout = {{ pattern = "checkerboard", parity = 0 }}
"""

WALKER = """
[[rooms.objects]]
id = "walker"
kind = "cart"
a = 49.0
b = 55.0
carpet = "a-carpet"
readers = [
  { id = "R1", offset = [20.5, -23.5] },
  { id = "R2", offset = [-20.5, -23.5] },
  { id = "R3", offset = [-20.5, 23.5] },
  { id = "R4", offset = [20.5, 23.5] },
]
[rooms.objects.motion]
waypoints = [[60.0, 60.0, 0.0], [60.0, 60.0, 0.0]]
carpets = ["a-carpet", "b-carpet"]
dwell_s = 0.8
speed_cm_s = 300.0
miss = 0.0
neighbour = 0.0
"""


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


def walking_building(building: str, room_a: str, room_b: str) -> str:
    """Two rooms of a carpet each and an object that is carried between them, back and forth."""
    rooms = []
    for room, endpoint, carpet in (("a", room_a, "a-carpet"), ("b", room_b, "b-carpet")):
        rooms.append(f'[[rooms]]\nid = "{room}"\nrouter_listen = ["{endpoint}"]\nkqml = {{ enabled = false }}\n')
        rooms.append(WALK_CARPET.format(id=carpet))
        if room == "a":
            rooms.append(WALKER)
    head = f'site = "bench"\n[zenoh]\nrouter_listen = ["{building}"]\nconnect = ["{building}"]\n'
    return head + "\n".join(rooms)


def handovers(count: int, timeout_s: float = 300.0) -> list[float]:
    """Milliseconds from the walker's first pose under a room's prefix to that room's ``object-entered-room``."""
    import threading
    from contextlib import ExitStack

    from roomsense.agents.context.agent import ContextAgent
    from roomsense.agents.object.build import build_object_agent
    from roomsense.agents.runtime import open_router, open_session
    from roomsense.protocol import codec
    from roomsense.protocol.building import parse_building
    from roomsense.protocol.messages import AnyMessage

    endpoints = [f"tcp/127.0.0.1:{free_port()}" for _ in range(3)]
    building = parse_building(walking_building(*endpoints))
    seen: list[tuple[float, str, object]] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:  # type: ignore[no-untyped-def]
        key = str(sample.key_expr)
        if "/objects/walker/pose" in key or key.endswith("/context/events"):
            message = codec.decode(sample.payload.to_bytes(), AnyMessage, codec.format_of(str(sample.encoding)))
            with lock:
                seen.append((time.perf_counter(), key, message))

    def entered() -> int:
        with lock:
            return sum(1 for _, _, m in seen if m.__struct_config__.tag == "object-entered-room")  # type: ignore[attr-defined]

    stop = threading.Event()
    with ExitStack() as stack:
        stack.enter_context(open_router(building.site_view()))
        views = {room: building.room(room) for room in ("a", "b")}
        for view in views.values():
            stack.enter_context(open_router(view))
        watcher = stack.enter_context(open_session(building.site_view()))
        watcher.declare_subscriber("bench/*/**", on_sample)
        for view in views.values():
            agent = ContextAgent(view, rebuild_timeout_s=0.5).start(stack.enter_context(open_session(view)))
            stack.callback(agent.close)
            threading.Thread(target=agent.run, args=(stop,), daemon=True).start()
        time.sleep(1.0)  # the routes between the routers settle
        walker = build_object_agent(views["a"], "walker").start(stack.enter_context(open_session(views["a"])))
        stack.callback(walker.close)
        stack.callback(stop.set)
        threading.Thread(target=walker.run, args=(stop,), daemon=True).start()
        deadline = time.monotonic() + timeout_s
        while entered() < count and time.monotonic() < deadline:
            time.sleep(0.1)
    with lock:
        samples = list(seen)
    deltas = []
    for when, key, message in samples:
        if message.__struct_config__.tag != "object-entered-room" or message.pose is None:  # type: ignore[attr-defined]
            continue
        room = key.split("/")[1]
        pose_key = f"bench/{room}/objects/walker/pose"
        first = [t for t, k, m in samples if k == pose_key and m.hlc == message.pose.hlc]  # type: ignore[attr-defined]
        if first:
            deltas.append((when - first[0]) * 1000.0)
    return deltas


def tls_ratio(samples: int) -> dict[str, object]:
    """bench/secure.py's side-by-side measurement: plain TCP and TLS + access control."""
    from secure import measure

    return measure(samples, 200.0, 50)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rooms", default="1,3,6", help="comma-separated room counts (default 1,3,6)")
    parser.add_argument("--objects", type=int, default=50, help="objects per room (default 50)")
    parser.add_argument("--hz", type=float, default=10.0, help="scan rate per object (default 10)")
    parser.add_argument("--seconds", type=float, default=6.0, help="measured run length per room count")
    parser.add_argument("--repeat", type=int, default=1, help="runs per room count; medians of the runs are shown")
    parser.add_argument("--handovers", type=int, default=40, help="handovers to time (default 40; 0: none)")
    parser.add_argument("--tls-samples", type=int, default=4000, help="samples per path for the TLS ratio (0: none)")
    parser.add_argument("--quick", action="store_true", help="1 and 2 rooms of 5 objects, 1.5 s runs")
    args = parser.parse_args()
    warmup_s = WARMUP_S
    if args.quick:
        args.rooms, args.objects, args.seconds, args.repeat, warmup_s = "1,2", 5, 1.5, 1, 0.5
        args.handovers, args.tls_samples = 2, 200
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
    if args.handovers:
        deltas = sorted(handovers(args.handovers))
        if not deltas:
            print("# handover: none seen")
            return 1
        p90 = deltas[min(len(deltas) - 1, int(len(deltas) * 0.9))]
        print(
            f"handover (first pose in the new room -> its object-entered-room), {len(deltas)} handovers:"
            f" p50 {statistics.median(deltas):.2f} ms, p90 {p90:.2f} ms, max {deltas[-1]:.2f} ms"
        )
    if args.tls_samples:
        result = tls_ratio(args.tls_samples)
        tcp, tls = result["tcp"], result["tls+acl"]
        print(
            f"TLS + access control vs plain TCP, {args.tls_samples} samples each, alternating:"
            f" p50 {tcp['p50_us']} vs {tls['p50_us']} us (x{result['ratio_p50']}),"  # type: ignore[index]
            f" p99 {tcp['p99_us']} vs {tls['p99_us']} us (x{result['ratio_p99']})"  # type: ignore[index]
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
