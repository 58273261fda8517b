"""Context agent throughput: pose updates per second through the real Zenoh subscriber path, and rebuild time.

Run by hand: ``.venv/bin/python bench/context.py [--objects 200] [--poses 300000]``; ``--quick`` runs
every measure once at tiny sizes, in a few seconds, to show that the paths still work.

* ``ingest``: a publisher in another process (spawned) puts pre-encoded Pose
  samples of N objects walking in a 40 m x 40 m hall with 20 zones, each
  object's liveliness token declared and every sample stamped, as an object
  agent does; the context agent in this process receives them on its
  subscriber, validates and decodes them and updates its state (zones with
  hysteresis, proximity grid, facing every 50 ms). The figure is poses handled
  per second, first to last sample, with validation and without it
  (``validate=False``), in alternating runs.
* ``state only``: the same poses decoded (and validated) and applied in a loop, no Zenoh, for the ratio.
* ``validation``: what the admission costs per pose on its own (``bench/validation.py``).
* ``rebuild``: objects' agents (real ObjectAgent, state queryables and tokens)
  are up; a new context agent is created and rebuilds its state; median of runs.
* ``kill -9``: the context agent runs as a process; it is killed with SIGKILL
  and spawned again; the time until ``context/objects`` is complete, nobody moving.

Figures are medians of ``--runs`` runs; the machine is shared, so compare the ratios.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import random
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.context.state import ContextState
from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.runtime import open_session, stamp
from roomsense.protocol import codec
from roomsense.protocol.deployment import ObjectConfig, ReaderConfig, parse_deployment
from roomsense.protocol.messages import Pose, Scan, TagRead
from roomsense.protocol.validation import Admission

sys.path.insert(0, str(Path(__file__).resolve().parent))
from validation import Sample, cost_per_sample, hlc_at  # bench/validation.py, beside this file

HALL_CM = 4000.0
CM2_PER_OBJECT = 80_000.0
"""The density of the scaling measures: one object per 8 m²."""


@dataclass(frozen=True)
class Sizes:
    objects: int = 200
    poses: int = 300_000
    runs: int = 3
    rebuild_objects: int = 100
    density_small: int = 100
    density_large: int = 2000
    density_poses: int = 60_000
    idle_s: float = 2.0
    """How long the ingest stays idle before the run counts as finished."""


QUICK = Sizes(
    objects=20,
    poses=3000,
    runs=1,
    rebuild_objects=5,
    density_small=20,
    density_large=200,
    density_poses=2000,
    idle_s=1.0,
)


def hall_for(objects: int) -> float:
    """The side of a square hall holding ``objects`` at the scaling density."""
    return math.sqrt(objects * CM2_PER_OBJECT)


def deployment_text(endpoint: str) -> str:
    zones = []
    for i in range(5):
        for j in range(4):
            x0, y0 = 200.0 + i * 750.0, 200.0 + j * 950.0
            zones.append(
                f'[[zones]]\nid = "z{i}{j}"\npolygon = [[{x0}, {y0}], [{x0 + 600}, {y0}], '
                f"[{x0 + 600}, {y0 + 700}], [{x0}, {y0 + 700}]]\n"
            )
    return (
        f'site = "bench"\nroom = "hall"\n[zenoh]\nconnect = ["{endpoint}"]\n[kqml]\nenabled = false\n'
        "[context]\nproximity_cm = 150.0\nfacing_range_cm = 800.0\n"
        "[validation]\nad_hoc_objects = true\nbounds_margin_cm = 300.0\n" + "\n".join(zones)
    )


def make_poses(objects: int, count: int, seed: int = 1, hall_cm: float = HALL_CM) -> list[Pose]:
    """Each object's poses numbered on from an agent start ``count / objects`` ms ago (as an agent's would be)."""
    rng = random.Random(seed)
    where = [[rng.uniform(0, hall_cm), rng.uniform(0, hall_cm), rng.uniform(0, 360)] for _ in range(objects)]
    poses = []
    base = int(time.time() * 1000) - count // objects - 1
    for n in range(count):
        i = n % objects
        p = where[i]
        p[0] = min(hall_cm, max(0.0, p[0] + rng.uniform(-8, 8)))
        p[1] = min(hall_cm, max(0.0, p[1] + rng.uniform(-8, 8)))
        p[2] = (p[2] + rng.uniform(-5, 5)) % 360
        poses.append(
            Pose(
                object=f"o{i}",
                seq=base + n // objects,
                time=time.time(),
                x=p[0],
                y=p[1],
                heading=p[2],
                sigma_xy=3.0,
                sigma_heading=2.0,
                readers=("R1", "R2", "R3", "R4"),
                estimator="rigid",
                hlc="7d2a/0a1b2c3d",
            )
        )
    return poses


def publisher(endpoint: str, objects: int, count: int, ready: mp.Event, go: mp.Event) -> None:  # type: ignore[type-arg]
    deployment = parse_deployment(deployment_text(endpoint))
    poses = make_poses(objects, count)
    payloads = [(f"bench/hall/objects/{p.object}/pose", codec.encode(p)) for p in poses]
    encoding = codec.encoding_for(poses[0])
    with open_session(deployment) as session:
        pubs = {
            key: session.declare_publisher(key, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK)
            for key in {k for k, _ in payloads}
        }
        tokens = [session.liveliness().declare_token(f"bench/hall/agents/object/o{i}") for i in range(objects)]
        ready.set()
        go.wait()
        for key, payload in payloads:
            pubs[key].put(payload, timestamp=session.new_timestamp())  # stamped, as every agent's sample is
        time.sleep(1.0)
        for pub in pubs.values():
            pub.undeclare()
        for token in tokens:
            token.undeclare()


def bench_ingest(
    endpoint: str, objects: int, count: int, idle_s: float, validate: bool = True
) -> tuple[float, int, int]:
    deployment = parse_deployment(deployment_text(endpoint))
    ctx = mp.get_context("spawn")
    ready, go = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=publisher, args=(endpoint, objects, count, ready, go))
    proc.start()
    with open_session(deployment) as session, ContextAgent(deployment, validate=validate).start(session) as agent:
        ready.wait(60)
        time.sleep(0.5)
        go.set()
        first = last = None
        seen = 0
        idle_since = time.monotonic()
        while time.monotonic() - idle_since < idle_s:
            handled = agent.ingest.handled
            now = time.monotonic()
            if handled != seen:
                if first is None:
                    first = now
                seen, last, idle_since = handled, now, now
            time.sleep(0.002)
        events = agent.published
        dropped = agent.ingest.dropped
        refused = agent.garbage.total
    proc.join(30)
    assert first is not None and last is not None
    if dropped:
        print(f"  ({dropped} samples dropped by the ingest queue)")
    if refused:
        print(f"  ({refused} samples refused: {dict(agent.garbage.by_reason)})")
    return seen / max(last - first, 1e-9), seen, events


def bench_state_only(
    objects: int,
    count: int,
    endpoint: str,
    hall_cm: float = HALL_CM,
    *,
    facing: bool = True,
    validate: bool = False,
) -> float:
    """Poses per second decoded (through the admission, with ``validate``) and applied, no Zenoh."""
    deployment = parse_deployment(deployment_text(endpoint))
    poses = make_poses(objects, count, hall_cm=hall_cm)
    samples = [Sample(p.object, codec.encode(p), hlc_at(p.time)) for p in poses]
    state = ContextState.for_deployment(deployment)
    decoder = msgspec.json.Decoder(Pose)
    admission = Admission(deployment)
    clock = time.time()
    for i in range(objects):
        admission.token("object", f"o{i}", True, clock)
    admit = admission.live_pose
    started = time.perf_counter()
    tick = started
    for sample in samples:
        if validate:
            pose = admit(sample.object_id, sample.payload, Pose, "json", sample.hlc, clock)
        else:
            pose = decoder.decode(sample.payload)
        state.update_pose(pose)
        now = time.perf_counter()
        if facing and now - tick >= 0.05:
            state.evaluate_facing()
            tick = now
    return count / (time.perf_counter() - started)


def bench_facing_per_object(objects: int, hall_cm: float, endpoint: str, runs: int) -> float:
    """Microseconds of one facing evaluation per moved object, every object moved."""
    deployment = parse_deployment(deployment_text(endpoint))
    poses = make_poses(objects, objects * 2, hall_cm=hall_cm)
    state = ContextState.for_deployment(deployment)
    for pose in poses[:objects]:
        state.update_pose(pose)
    state.evaluate_facing()
    samples = []
    for run in range(runs):
        for pose in poses[objects:]:
            state.update_pose(
                msgspec.structs.replace(pose, seq=pose.seq + 10 * objects * (run + 1), time=pose.time + run)
            )
        started = time.perf_counter()
        state.evaluate_facing()
        samples.append((time.perf_counter() - started) / objects * 1e6)
    return statistics.median(samples)


def bench_rebuild(endpoint: str, objects: int) -> float:
    deployment = parse_deployment(deployment_text(endpoint))
    rng = random.Random(3)
    with open_session(deployment) as objects_session:
        agents = []
        for i in range(objects):
            pose = Pose(
                object=f"r{i}",
                seq=0,
                time=0.0,
                x=rng.uniform(0, HALL_CM),
                y=rng.uniform(0, HALL_CM),
                heading=90.0,
                sigma_xy=2.0,
                sigma_heading=1.0,
                readers=("R1",),
                estimator="rigid",
            )
            obj = ObjectConfig(id=f"r{i}", a=40.0, b=40.0, readers=(ReaderConfig(id="R1", offset=(0.0, 0.0)),))
            agent = ObjectAgent(deployment, obj, lambda _s, p=pose: p, keepalive_s=3600.0).start(objects_session)
            now, _, timestamp = stamp(objects_session)
            agent.process(Scan(object=obj.id, seq=1, time=now, reads=(TagRead("R1", now),)), timestamp)
            agents.append(agent)
        time.sleep(0.5)
        with open_session(deployment) as session:
            started = time.perf_counter()
            with ContextAgent(deployment).start(session) as context:
                restored = context.rebuild()
                elapsed = time.perf_counter() - started
            assert restored == objects, (restored, objects)
        for agent in agents:
            agent.close()
    return elapsed


def bench_kill_restart(endpoint: str, objects: int, runs: int) -> list[float]:
    """Seconds from spawning a context agent process (after a kill -9 of the previous one) to a complete state."""
    import json
    import signal
    import subprocess
    import tempfile

    text = deployment_text(endpoint)
    deployment = parse_deployment(text)
    with tempfile.TemporaryDirectory() as folder, open_session(deployment) as session:
        (Path(folder) / "deployment.toml").write_text(text)
        agents = []
        for i in range(objects):
            obj = ObjectConfig(id=f"k{i}", a=40.0, b=40.0, readers=(ReaderConfig(id="R1", offset=(0.0, 0.0)),))
            pose = Pose(
                object=obj.id,
                seq=0,
                time=0.0,
                x=100.0 + 37.0 * i,
                y=100.0 + 11.0 * i,
                heading=0.0,
                sigma_xy=2.0,
                sigma_heading=1.0,
                readers=("R1",),
                estimator="rigid",
            )
            agent = ObjectAgent(deployment, obj, lambda _s, p=pose: p, keepalive_s=3600.0).start(session)
            now, _, timestamp = stamp(session)
            agent.process(Scan(object=obj.id, seq=1, time=now, reads=(TagRead("R1", now),)), timestamp)
            agents.append(agent)
        command = [sys.executable, "-m", "roomsense.agents", "agent", "context", "-d", folder, "--no-kqml"]

        def complete() -> bool:
            for reply in session.get("bench/hall/context/objects", timeout=1.0):
                if reply.ok is not None:
                    views = json.loads(reply.ok.payload.to_bytes())
                    return len(views) == objects and all(v["pose"] and v["alive"] for v in views)
            return False

        times = []
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            for _ in range(runs):
                while not complete():
                    time.sleep(0.01)
                process.send_signal(signal.SIGKILL)
                process.wait()
                started = time.perf_counter()
                process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                while not complete():
                    time.sleep(0.01)
                times.append(time.perf_counter() - started)
        finally:
            process.send_signal(signal.SIGTERM)
            process.wait(15)
            for agent in agents:
                agent.close()
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=Sizes.objects)
    parser.add_argument("--poses", type=int, default=Sizes.poses)
    parser.add_argument("--runs", type=int, default=Sizes.runs)
    parser.add_argument("--rebuild-objects", type=int, default=Sizes.rebuild_objects)
    parser.add_argument("--quick", action="store_true", help="every measure once at tiny sizes (a few seconds)")
    args = parser.parse_args()
    sizes = (
        QUICK
        if args.quick
        else Sizes(objects=args.objects, poses=args.poses, runs=args.runs, rebuild_objects=args.rebuild_objects)
    )
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from support.network import free_port, loopback_config

    runs = range(sizes.runs)
    small_hall, large_hall = hall_for(sizes.density_small), hall_for(sizes.density_large)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(loopback_config("router", listen=[endpoint])):
        ingest, unchecked = [], []
        for _ in runs:  # alternating: the machine's load falls on both alike
            ingest.append(bench_ingest(endpoint, sizes.objects, sizes.poses, sizes.idle_s))
            unchecked.append(bench_ingest(endpoint, sizes.objects, sizes.poses, sizes.idle_s, validate=False))
        state_only, state_checked = [], []
        for _ in runs:
            state_only.append(bench_state_only(sizes.objects, sizes.poses // 3, endpoint))
            state_checked.append(bench_state_only(sizes.objects, sizes.poses // 3, endpoint, validate=True))
        cost_samples = [Sample(p.object, codec.encode(p), hlc_at(p.time)) for p in make_poses(sizes.objects, 50_000)]
        plain_us, checked_us = cost_per_sample(
            parse_deployment(deployment_text(endpoint)), cost_samples, Pose, max(3, sizes.runs)
        )
        rebuilds = [bench_rebuild(endpoint, sizes.rebuild_objects) for _ in runs]
        # same density (one object per 8 m²), 20x the objects: the per-update cost should not grow
        small = [
            bench_state_only(sizes.density_small, sizes.density_poses, endpoint, small_hall, facing=False) for _ in runs
        ]
        facing_small = bench_facing_per_object(sizes.density_small, small_hall, endpoint, sizes.runs)
        facing_large = bench_facing_per_object(sizes.density_large, large_hall, endpoint, sizes.runs)
        restarts = bench_kill_restart(endpoint, sizes.rebuild_objects, sizes.runs)
        large = [
            bench_state_only(sizes.density_large, sizes.density_poses, endpoint, large_hall, facing=False) for _ in runs
        ]
    rate = statistics.median(r for r, _, _ in ingest)
    rate_unchecked = statistics.median(r for r, _, _ in unchecked)
    alone = statistics.median(state_only)
    alone_checked = statistics.median(state_checked)
    print(f"objects {sizes.objects}, zones 20, poses per run {sizes.poses}, runs {sizes.runs} (medians)")
    print(f"ingest through Zenoh, validated:         {rate:10,.0f} poses/s  (handled {ingest[0][1]:,} in run 1)")
    print(
        f"ingest through Zenoh, without validation:{rate_unchecked:10,.0f} poses/s  (ratio {rate / rate_unchecked:.2f})"
    )
    print(f"state only (decode + update, no Zenoh):  {alone:10,.0f} poses/s")
    print(
        f"state only, validated:                   {alone_checked:10,.0f} poses/s  (ratio {alone_checked / alone:.2f})"
    )
    print(
        f"validation per pose: {checked_us - plain_us:.2f} µs"
        f" (decode alone {plain_us:.2f} µs, decode + validation {checked_us:.2f} µs)"
    )
    print(f"ratio Zenoh path / state only:           {rate / alone_checked:10.2f}")
    print(f"context events published per run:        {statistics.median(e for _, _, e in ingest):10,.0f}")
    rebuild_ms = statistics.median(rebuilds) * 1000
    print(f"rebuild of {sizes.rebuild_objects} objects (new agent, tokens + state get): {rebuild_ms:.0f} ms")
    small_rate, large_rate = statistics.median(small), statistics.median(large)
    print(
        f"zones + proximity only, {sizes.density_small} vs {sizes.density_large} objects at equal density:"
        f" {small_rate:,.0f} vs {large_rate:,.0f} poses/s (ratio {large_rate / small_rate:.2f})"
    )
    print(
        f"facing per moved object, {sizes.density_small} vs {sizes.density_large} objects at equal density:"
        f" {facing_small:.1f} vs {facing_large:.1f} µs (ratio {facing_large / facing_small:.2f})"
    )
    print(
        f"kill -9 + restart of the context agent process, {sizes.rebuild_objects} objects, none moving:"
        f" state complete {statistics.median(restarts):.2f} s after the spawn (interpreter start included)"
    )
    print(f"target ≥ 50,000 poses/s: {'met' if rate >= 50_000 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
