"""Benchmark of the interference simulator and the positioning algorithms (run by hand, not by pytest).

    .venv/bin/python bench/interference.py [--repeats 5]
    .venv/bin/python bench/interference.py --quick     # 20 runs per point, 100 terminals, one repeat

1. One figure (3b: 5 points x 1,000 runs x SA/WA/ML) end to end, median of the repeats (budget 10 s).
2. Per-algorithm cost on identical detections (1,000 single-user runs, delta = 1 m, Rmax = 5 m):
   median batch time, time per estimate and the ratio to SA, beside the flop-count ratio.
3. The location server's per-TagList cost (LocationEstimator.estimate, one terminal at a time).
4. The multi-user figures 9a (1-50 users) and 10a (40 users, Rmax up to 5 m, the heaviest) end to end.
Medians, not means: the machine is shared.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from roomsense.agents.sim.interference import SimParams, detect
from roomsense.agents.sim.interference_figures import figure, run_figure
from roomsense.protocol.location.algorithms import (
    flops,
    multilateration_batch,
    nonlinear_batch,
    simple_average_batch,
    weighted_average_batch,
)
from roomsense.protocol.location.config import TagGridConfig
from roomsense.protocol.location.estimator import LocationEstimator
from roomsense.protocol.location.pathloss import PathLossModel
from roomsense.protocol.location.repository import TagRepository
from roomsense.protocol.messages import DetectedTag, TagList


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_figure(repeats: int, runs: int) -> None:
    fig = figure("3b")
    seconds = median_time(lambda: run_figure(fig, runs=runs, seed=0), repeats)
    verdict = "within" if seconds <= 10.0 else "OVER"
    print(f"fig. 3b, 5 points x {runs} runs x 3 algorithms: median {seconds:.2f} s ({verdict} the 10 s budget)")


def bench_algorithms(repeats: int, terminals: int) -> None:
    params = SimParams(spacing=1.0, read_range=5.0)
    det = detect(params, terminals, np.random.default_rng(0))
    wa = weighted_average_batch(det.positions, det.rss, det.mask)  # NLS starts from WA; its cost is not counted
    cases: dict[str, Callable[[], object]] = {
        "SA": lambda: simple_average_batch(det.positions, det.mask),
        "WA": lambda: weighted_average_batch(det.positions, det.rss, det.mask),
        "ML": lambda: multilateration_batch(det.positions, params.path_loss.distance(det.rss), det.mask, det.rss),
        "NLS": lambda: nonlinear_batch(
            det.positions, params.path_loss.distance(det.rss), det.mask, wa, min_distance=0.1
        ),
    }
    n = det.mask.sum(axis=1)
    base_time = None
    base_flops = float(flops("sa", n).mean())
    setting = f"{terminals} terminals, {n.mean():.1f} tags each (delta 1 m, Rmax 5 m)"
    print(f"\nalgorithms on identical detections: {setting}")
    print(f"{'':>4} {'batch ms':>9} {'us/estimate':>12} {'time ratio':>11} {'flops':>8} {'flop ratio':>11}")
    for name, fn in cases.items():
        seconds = median_time(fn, repeats * 4)
        base_time = base_time or seconds
        cost = float(flops(name.lower(), n).mean())
        print(
            f"{name:>4} {seconds * 1e3:9.2f} {seconds * 1e6 / len(n):12.2f} {seconds / base_time:11.2f} "
            f"{cost:8.0f} {cost / base_flops:11.2f}"
        )


def bench_server_estimate(repeats: int, taglists: int) -> None:
    grid = TagGridConfig(id="g", length=1200.0, width=800.0, spacing=100.0, prefix="g")
    estimator = LocationEstimator(TagRepository.from_grids([(grid, None)]), PathLossModel())
    model = PathLossModel()
    rng = np.random.default_rng(1)
    ids, xy = estimator.repository.arrays()
    lists = []
    for seq in range(taglists):
        truth = rng.uniform((200, 200), (1000, 600))
        d = np.hypot(*(xy - truth).T) / 100
        near = np.flatnonzero(d <= 3.0)
        rss = model.rss(d[near], rng.normal(0, 1.8, near.size))
        lists.append(
            TagList("t", seq, 0.0, tuple(DetectedTag(ids[i], float(r)) for i, r in zip(near, rss, strict=True)))
        )
    tags = np.mean([len(t.tags) for t in lists])
    print(f"\nlocation server, one TagList at a time, median per call ({tags:.1f} tags, Rmax 3 m):")
    base = None
    for name in ("sa", "wa", "ml", "nls"):
        per_call = []
        for _ in range(repeats):
            for taglist in lists:
                start = time.perf_counter()
                estimator.estimate(taglist, name)
                per_call.append(time.perf_counter() - start)
        seconds = statistics.median(per_call)
        base = base or seconds
        print(f"  {name:>3}: {seconds * 1e6:7.1f} us per estimate (x{seconds / base:.2f} of sa)")


def bench_multi_user(repeats: int, runs: int) -> None:
    print()
    for figure_id, what in (("9a", "6 points (1-50 users)"), ("10a", "5 points (40 users, Rmax 3-5 m)")):
        fig = figure(figure_id)
        seconds = median_time(lambda fig=fig: run_figure(fig, runs=runs, seed=0), max(1, repeats // 2))
        print(f"fig. {figure_id}, {what} x {runs} runs x 3 algorithms: median {seconds:.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="20 runs per point, 100 terminals, 20 tag lists, 1 repeat")
    args = parser.parse_args()
    runs, terminals, taglists = (20, 100, 20) if args.quick else (1000, 1000, 200)
    if args.quick:
        args.repeats = 1
    bench_figure(args.repeats, runs)
    bench_algorithms(args.repeats, terminals)
    bench_server_estimate(args.repeats, taglists)
    bench_multi_user(args.repeats, runs)


if __name__ == "__main__":
    main()
