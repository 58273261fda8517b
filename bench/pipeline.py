"""Scan-to-subscriber latency of object agents, and how it scales with the number of objects.

    .venv/bin/python bench/pipeline.py                      # 1, 10, 100, 1000 objects at 10 Hz
    .venv/bin/python bench/pipeline.py --objects 100 --seconds 10
    .venv/bin/python bench/pipeline.py --quick              # 1 and 10 objects, short runs (seconds)

Everything runs on loopback in separate processes: a Zenoh router (this process), publisher
processes each running many simulated objects (every object has its own SimulatedObject,
estimator, ObjectAgent with its publishers, liveliness token and state queryable, exactly as in
``roomsense agent object``), and subscriber processes that timestamp each pose sample on arrival.
Latency is arrival time minus the pose's ``time`` (the scan's HLC stamp, taken before the readers
are read), so it covers reading, estimating, event detection, encoding, the router hop and delivery.

Each object scans at ``--hz``, phases spread evenly over the period; its poses are all published
(keep-alive 0) so every scan yields one sample. The first second of each run is discarded.
The figures are medians over the run; the machine is shared, so compare the ratios of one run.
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import msgspec
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEPLOYMENT = ROOT / "deployments" / "smart-room"
WARMUP_S = 1.0
MIN_SAMPLES = 300
MAX_BASELINE_S = 31.0


class _PoseTime(msgspec.Struct):
    time: float
    object: str


def bench_objects(deployment, worker: int, count: int):  # type: ignore[no-untyped-def]
    """``count`` copies of the smart room's stand, each on its own looping path across the carpet."""
    from roomsense.protocol.deployment import MotionConfig

    stand = deployment.object("stand")
    rng = np.random.default_rng(worker)
    objects = []
    for i in range(count):
        xs = rng.uniform(50, 250, 3)
        ys = rng.uniform(40, 140, 3)
        hs = rng.uniform(0, 360, 3)
        motion = MotionConfig(
            waypoints=tuple((float(x), float(y), float(h)) for x, y, h in zip(xs, ys, hs, strict=True)),
            speed_cm_s=30.0,
            dwell_s=0.0,
            seed=worker * 100_000 + i,
        )
        objects.append(msgspec.structs.replace(stand, id=f"w{worker:02d}-{i:04d}", motion=motion))
    return objects


def publisher(  # type: ignore[no-untyped-def]
    worker: int, count: int, hz: float, seconds: float, endpoint: str, start, ready, results, room: str = ""
) -> None:
    """``count`` object agents on one session, scanning at ``hz`` (``room``: the smart room under another room id)."""
    from roomsense.agents.object.agent import ObjectAgent
    from roomsense.agents.object.estimation import make_estimator
    from roomsense.agents.runtime import load_deployment, open_session, stamp
    from roomsense.agents.sim.motion import SimulatedObject
    from roomsense.protocol.messages import Scan

    deployment = load_deployment(DEPLOYMENT)
    objects = bench_objects(deployment, worker, count)
    deployment = msgspec.structs.replace(deployment, objects=tuple(objects), room=room or deployment.room)
    with open_session(deployment, connect=[endpoint]) as session:
        agents = []
        for obj in objects:
            estimator = make_estimator(deployment, obj, "rigid")
            agent = ObjectAgent(deployment, obj, estimator, keepalive_s=0.0).start(session)
            agents.append((agent, SimulatedObject(deployment, obj)))
        gc.collect()
        gc.freeze()  # the agents' long-lived state is never scanned again: no full collections mid-run
        ready.put(worker)
        start.wait()
        period = 1.0 / hz
        t0 = time.monotonic() + 0.05
        cpu0 = time.process_time()
        scans = 0
        cycle = 0
        while True:
            base = t0 + cycle * period
            if base - t0 >= seconds:
                break
            for index, (agent, simulated) in enumerate(agents):
                due = base + period * index / count
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                unix, _hlc, timestamp = stamp(session)
                reads = tuple(simulated.scan())
                scan = Scan(object=agent.object_id, seq=scans, time=unix, reads=reads)
                agent.process(scan, timestamp)
                scans += 1
            cycle += 1
        cpu = time.process_time() - cpu0
        for agent, _simulated in agents:
            agent.close()
    results.put(("publisher", (room, worker), scans, cpu))


def subscriber(groups: list[str], endpoint: str, prefix: str, warmup_s: float, stop, ready, results) -> None:  # type: ignore[no-untyped-def]
    from roomsense.agents.runtime import open_session

    # Floats and bytes are not tracked by the garbage collector, so the growing lists cost no GC pauses.
    arrivals: list[float] = []
    payloads: list[bytes] = []
    add_arrival, add_payload = arrivals.append, payloads.append
    now = time.time

    def on_pose(sample) -> None:  # type: ignore[no-untyped-def]
        add_arrival(now())
        add_payload(sample.payload.to_bytes())

    with open_session(connect=[endpoint]) as session:
        subs = [session.declare_subscriber(f"{prefix}/objects/{group}-$*/pose", on_pose) for group in groups]
        ready.put(groups)
        stop.wait()
        for sub in subs:
            sub.undeclare()
    decoder = msgspec.json.Decoder(_PoseTime)
    first = arrivals[0] if arrivals else 0.0
    latencies = [
        arrival - decoder.decode(payload).time
        for arrival, payload in zip(arrivals, payloads, strict=True)
        if arrival - first >= warmup_s
    ]
    results.put(("subscriber", groups, len(arrivals), np.array(latencies, dtype=np.float64)))


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def run(
    count: int, workers: int, hz: float, seconds: float, subscriber_count: int, warmup_s: float = WARMUP_S
) -> dict[str, float]:
    from roomsense.agents.runtime import open_router

    ctx = mp.get_context("spawn")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = "lab/smart-room"
    per_worker = [count // workers + (1 if w < count % workers else 0) for w in range(workers)]
    per_worker = [n for n in per_worker if n]
    with open_router(listen=[endpoint]):
        start = ctx.Event()
        stop = ctx.Event()
        ready = ctx.Queue()
        results = ctx.Queue()
        groups = [f"w{w:02d}" for w in range(len(per_worker))]
        shares = [groups[k::subscriber_count] for k in range(min(subscriber_count, len(groups)))]
        subscribers = [
            ctx.Process(target=subscriber, args=(share, endpoint, prefix, warmup_s, stop, ready, results))
            for share in shares
        ]
        publishers = [
            ctx.Process(target=publisher, args=(w, n, hz, seconds, endpoint, start, ready, results))
            for w, n in enumerate(per_worker)
        ]
        processes = subscribers + publishers
        for process in processes:
            process.start()
        for _ in processes:
            ready.get(timeout=120)
        time.sleep(0.5)
        start.set()
        latencies = []
        scans = 0
        cpu = 0.0
        received = 0
        for _ in publishers:
            _kind, _who, n, value = results.get(timeout=seconds + 120)
            scans += n
            cpu += value
        time.sleep(0.5)  # let the last samples arrive
        stop.set()
        for _ in subscribers:
            _kind, _who, n, value = results.get(timeout=120)
            received += n
            latencies.append(value)
        for process in processes:
            process.join(30)
    lat = np.concatenate(latencies) * 1000.0 if latencies else np.zeros(1)
    return {
        "objects": count,
        "workers": len(per_worker) + len(subscribers),
        "scans": scans,
        "received": received,
        "p50": float(np.percentile(lat, 50)),
        "p99": float(np.percentile(lat, 99)),
        "cpu_us_per_scan": cpu / max(scans, 1) * 1e6,
        "rate": scans / seconds,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", default="1,10,100,1000", help="comma-separated object counts")
    parser.add_argument("--hz", type=float, default=10.0, help="scan rate per object (default 10)")
    parser.add_argument("--seconds", type=float, default=6.0, help="measured run length per count")
    parser.add_argument("--per-worker", type=int, default=500, help="objects per publisher process (default 500)")
    parser.add_argument("--subscribers", type=int, default=1, help="subscriber processes (default 1)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per count; medians of the runs are shown")
    parser.add_argument("--quick", action="store_true", help="1 and 10 objects, 1.5 s runs, 0.5 s warm-up")
    args = parser.parse_args()
    warmup_s, min_samples = WARMUP_S, MIN_SAMPLES
    if args.quick:
        args.objects, args.seconds, args.repeat = "1,10", 1.5, 1
        warmup_s, min_samples = 0.5, 0
    counts = [int(c) for c in args.objects.split(",")]
    print(f"# pipeline: scan -> pose sample at a subscriber, {args.hz:g} Hz per object, {args.seconds:g} s per run")
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, python {sys.version.split()[0]}")
    header = f"{'objects':>8} {'procs':>5} {'poses/s':>8} {'recv %':>7} {'p50 ms':>7} {'p99 ms':>7}"
    print(header + f" {'cpu us/scan':>11} {'p50 ratio':>9} {'p99 ratio':>9}")
    baseline: dict[str, float] | None = None
    last: dict[str, float] | None = None
    for count in counts:
        workers = max(1, -(-count // args.per_worker))
        # small counts run longer so that their p99 rests on a few hundred samples
        seconds = max(args.seconds, min(MAX_BASELINE_S, min_samples / (count * args.hz) + warmup_s))
        runs = [run(count, workers, args.hz, seconds, args.subscribers, warmup_s) for _ in range(args.repeat)]
        row = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
        if baseline is None:
            baseline = row
        received = 100.0 * row["received"] / max(row["scans"], 1)
        print(
            f"{count:>8} {int(row['workers']):>5} {row['rate']:>8.0f} {received:>7.1f} {row['p50']:>7.3f}"
            f" {row['p99']:>7.3f} {row['cpu_us_per_scan']:>11.0f}"
            f" {row['p50'] / baseline['p50']:>9.2f} {row['p99'] / baseline['p99']:>9.2f}",
            flush=True,
        )
        last = row
    if baseline is not None and last is not baseline:
        print(
            f"# per-object latency, {int(last['objects'])} objects vs {int(baseline['objects'])}:"
            f" p50 x{last['p50'] / baseline['p50']:.2f}, p99 x{last['p99'] / baseline['p99']:.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
