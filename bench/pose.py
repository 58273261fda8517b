"""Pose estimation cost: per scan (what an object agent pays) and in batch (sweeps), both estimators.

Per scan: ``estimate()`` on simulated scans of the smart-room stand (reads as TagRead
with carpet cells, resolved and validated each time), timed call by call; the two
estimators alternate over the same scans, and the median of each is printed.
Batch: ``estimate_batch()`` on arrays of simulated scans, median of several runs,
as poses per second. The machine is shared: read medians and ratios.

    .venv/bin/python bench/pose.py [--scans 5000] [--batch 1000000] [--runs 5]
    .venv/bin/python bench/pose.py --quick      # 300 scans, batches of 20000, 2 runs
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from roomsense.agents.runtime import load_deployment
from roomsense.agents.sim.carpet import CarpetPhysics, ReadPhysics, random_poses, simulate_scans
from roomsense.protocol.estimators import estimate, estimate_batch, layout_of
from roomsense.protocol.messages import TagRead

ROOT = Path(__file__).resolve().parents[1]
PER_SCAN_TARGET_US = 50.0
BATCH_TARGET = 1_000_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=5000, help="scans timed one by one (default 5000)")
    parser.add_argument("--batch", type=int, default=1_000_000, help="scans per batch run (default 1000000)")
    parser.add_argument("--runs", type=int, default=5, help="batch runs per estimator (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="300 scans, batches of 20000, 2 runs")
    args = parser.parse_args()
    if args.quick:
        args.scans, args.batch, args.runs = 300, 20_000, 2

    deployment = load_deployment(ROOT / "deployments" / "smart-room")
    carpet = deployment.carpet()
    stand = deployment.object("stand")
    layout = layout_of(stand)
    physics = CarpetPhysics(carpet, ReadPhysics(radius_cm=7.0, miss=0.05, neighbour=0.05, wrong=0.0))
    rng = np.random.default_rng(args.seed)

    poses = random_poses(carpet, stand.a, stand.b, args.scans, rng)
    tags, _, _ = simulate_scans(physics, layout.offsets_array, poses, rng)
    scans = [
        [
            TagRead(reader=layout.reader_ids[i], time=0.0, cell=physics.tags.cell(int(tag), carpet=carpet.id))
            for i, tag in enumerate(row)
            if tag >= 0
        ]
        for row in tags
    ]
    for reads in scans[:200]:  # warm caches
        estimate(stand, carpet, reads)
        estimate(stand, carpet, reads, estimator="paper")
    timings: dict[str, list[float]] = {"rigid": [], "paper": []}
    clock = time.perf_counter_ns
    for reads in scans:
        for name in ("rigid", "paper"):
            start = clock()
            estimate(stand, carpet, reads, estimator=name)
            timings[name].append((clock() - start) / 1000)
    per_scan = {name: statistics.median(values) for name, values in timings.items()}
    p90 = {name: float(np.percentile(values, 90)) for name, values in timings.items()}

    poses = random_poses(carpet, stand.a, stand.b, args.batch, rng)
    _, points, mask = simulate_scans(physics, layout.offsets_array, poses, rng)
    batch_s: dict[str, list[float]] = {"rigid": [], "paper": []}
    for _ in range(args.runs):
        for name in ("rigid", "paper"):
            start = time.perf_counter()
            estimate_batch(stand, carpet, points, mask, estimator=name)
            batch_s[name].append(time.perf_counter() - start)
    throughput = {name: args.batch / statistics.median(values) for name, values in batch_s.items()}

    print(f"pose estimation, smart-room stand, radius 7 cm, 5 % misses, 5 % neighbour reads (seed {args.seed})")
    print(f"\nper scan, estimate() from TagReads, median of {args.scans} scans (p90):")
    for name in ("rigid", "paper"):
        print(f"  {name:6} {per_scan[name]:8.1f} µs  ({p90[name]:.1f})")
    print(f"  rigid / paper: {per_scan['rigid'] / per_scan['paper']:.2f}x the time")
    verdict = "meets" if per_scan["rigid"] <= PER_SCAN_TARGET_US else "misses"
    print(f"  rigid {verdict} the {PER_SCAN_TARGET_US:.0f} µs target")
    print(f"\nbatch, estimate_batch() on {args.batch} scans, median of {args.runs} runs:")
    for name in ("rigid", "paper"):
        seconds = statistics.median(batch_s[name])
        print(f"  {name:6} {throughput[name]:12,.0f} poses/s  ({seconds * 1000:.0f} ms per run)")
    print(f"  rigid / paper: {throughput['paper'] / throughput['rigid']:.2f}x the time")
    for name in ("rigid", "paper"):
        speedup = throughput[name] * per_scan[name] / 1e6
        print(f"  {name} batch is {speedup:.0f}x the per-scan rate")
    verdict = "meets" if throughput["rigid"] >= BATCH_TARGET else "misses"
    print(f"  rigid {verdict} the {BATCH_TARGET:,} poses/s target")


if __name__ == "__main__":
    main()
