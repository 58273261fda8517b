"""``roomsense sim carpet``: the carpet paper's two experiments and a random-pose sweep, both estimators."""

from __future__ import annotations

import argparse
from typing import Any

import msgspec
import numpy as np

from roomsense.agents.runtime import UsageError
from roomsense.agents.sim.carpet import ReadPhysics, random_sweep, replay
from roomsense.agents.sim.motion import TEST1, TEST2

from .command import Command, add_deployment_flag, deployment_of


def _probability(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text} is not a probability in [0, 1]")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be >= 1")
    return value


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--object", "-o", help="the simulated object (default: the deployment's first)")
    parser.add_argument("--poses", type=_positive_int, default=10_000, metavar="N", help="random poses (default 10000)")
    parser.add_argument("--repeats", type=_positive_int, default=100, metavar="K", help="scans per test position (100)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    parser.add_argument("--radius", type=float, default=7.0, metavar="CM", help="read radius in cm (default 7)")
    parser.add_argument("--miss", type=_probability, default=0.05, metavar="P", help="miss probability (0.05)")
    parser.add_argument("--neighbour", type=_probability, default=0.05, metavar="P", help="neighbour-read probability")
    parser.add_argument("--wrong", type=_probability, default=0.0, metavar="P", help="wrong-ID probability (0.0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object {paper: {...}, rigid: {...}}")


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    if args.object:
        obj = deployment.object(args.object)
    elif deployment.objects:
        obj = deployment.objects[0]
    else:
        raise UsageError(f"deployment {args.deployment} has no objects to simulate")
    carpet = deployment.carpet(obj.carpet)
    if args.radius <= 0:
        raise UsageError(f"--radius must be > 0 cm, got {args.radius}")
    physics = ReadPhysics(radius_cm=args.radius, miss=args.miss, neighbour=args.neighbour, wrong=args.wrong)
    sweep = random_sweep(obj, carpet, physics, poses=args.poses, seed=args.seed)
    tests = {
        name: replay(obj, carpet, physics, np.array(stops), repeats=args.repeats, seed=args.seed + 1 + i)
        for i, (name, stops) in enumerate((("test1", TEST1), ("test2", TEST2)))
    }
    report = {
        name: {**sweep[name], "test1": tests["test1"][name], "test2": tests["test2"][name]}
        for name in ("paper", "rigid")
    }
    if args.json:
        print(msgspec.json.encode(report).decode())
        return 0
    print(
        f"object {obj.id} on carpet {carpet.id}: radius {args.radius:g} cm, miss {args.miss:.0%}, "
        f"neighbour {args.neighbour:.0%}, wrong-ID {args.wrong:.0%}, seed {args.seed}"
    )
    _table(f"random sweep: {args.poses} poses", sweep)
    _table(f"test 1 (paper Tables III-IV): {len(TEST1)} positions x {args.repeats} scans", tests["test1"])
    _table(f"test 2 (paper Tables V-VI): {len(TEST2)} headings x {args.repeats} scans", tests["test2"])
    return 0


def _table(title: str, results: dict[str, dict[str, Any]]) -> None:
    print(f"\n{title}")
    print(
        f"  {'':6} {'position cm: mean':>18} {'sd':>6} {'p95':>6}   {'heading deg: mean':>17} {'sd':>6} {'p95':>6}"
        f"   {'fix rate':>8}"
    )
    for name in ("paper", "rigid"):
        r = results[name]
        print(
            f"  {name:6} {r['position_mean_cm']:18.2f} {r['position_sd_cm']:6.2f} {r['position_p95_cm']:6.2f}"
            f"   {r['heading_mean_deg']:17.2f} {r['heading_sd_deg']:6.2f} {r['heading_p95_deg']:6.2f}"
            f"   {r['fix_rate']:8.2%}"
        )
    paper, rigid = results["paper"], results["rigid"]
    print(
        f"  rigid is {paper['position_mean_cm'] / rigid['position_mean_cm']:.2f}x better on position, "
        f"{paper['heading_mean_deg'] / rigid['heading_mean_deg']:.2f}x on heading; "
        f"rigid rejected {rigid['rejected']} reads, gave no fix {rigid['no_fix']} times"
    )
    print("  by readers that read:")
    for count, split in sorted(paper["by_readers"].items(), reverse=True):
        other = rigid["by_readers"][count]
        print(
            f"    {count}: {split['share']:6.1%} of scans   paper {_fmt(split['position_mean_cm'], 'cm')}"
            f" {_fmt(split['heading_mean_deg'], 'deg')}   rigid {_fmt(other['position_mean_cm'], 'cm')}"
            f" {_fmt(other['heading_mean_deg'], 'deg')}  (fix rate {other['fix_rate']:.1%})"
        )


def _fmt(value: float | None, unit: str) -> str:
    return f"{'-':>6} {unit:3}" if value is None else f"{value:6.2f} {unit:3}"


COMMANDS = [
    Command(
        path=("sim", "carpet"),
        help="replay the carpet paper's experiments and a random-pose sweep with both estimators",
        configure=_configure,
        run=_run,
        group_help="simulations",
    )
]
