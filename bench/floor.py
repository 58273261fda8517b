"""Floor scan cycles against the simulated master circuits, next to the latency model (eq. 10).

Runs the floor agent's own cycle (poll every tile, track, publish) against
simulated masters that answer with the model's timing on ptys. The simulated
masters run in a separate process (started with ``spawn``) so their timing
does not share the agent's interpreter; the agent opens them as hardware
(``master:///path/of/the/pty``). Prints, per layout, the median and
90th-percentile cycle next to the model's prediction and their ratio.

    .venv/bin/python bench/floor.py [--cycles 40] [--quick]

``--quick`` runs every layout for 3 cycles, to show the benchmark still works (its
figures are then not judged).
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import threading
from pathlib import Path

LAYOUTS = (("12 tiles, 1 master", 12, 1), ("48 tiles, 1 master", 48, 1), ("48 tiles, 4 masters", 48, 4))
QUICK_CYCLES = 3


def floor_toml(tiles: int, masters: int) -> str:
    from roomsense.protocol.floor.latency import split_tiles

    lines = [
        'site = "bench"',
        'room = "floor"',
        "[zenoh]",
        'mode = "peer"',
        "connect = []",
        "[[floors]]",
        'id = "f"',
        f"tiles = {tiles}",
        "columns = 8",
        "baud = 38400",
        "t_reader_ms = 100.0",
        "sim = { seed = 1, error_rate = 0.1108 }",
    ]
    for index, run in enumerate(split_tiles(tiles, masters)):
        lines += ["[[floors.masters]]", f'id = "m{index + 1}"', 'spec = "sim://"', f"tiles = {list(run)}"]
    return "\n".join(lines) + "\n"


def serve_sims(toml: str, link_dir: str, ready: multiprocessing.Queue, stop: multiprocessing.Event) -> None:  # type: ignore[type-arg]
    """The child process: the floor's simulated masters on ptys, until ``stop``."""
    from roomsense.agents.floor.sim import FloorWorld, simulated_master
    from roomsense.protocol.deployment import parse_deployment

    floor = parse_deployment(toml).floors[0]
    world = FloorWorld(floor.tiles, floor.columns)
    for k, tag in enumerate(("0A00B1C2D3", "0A00B1C2D4", "0A00B1C2D5", "0A00B1C2D6")):
        world.place(tag, 1 + k * (floor.tiles // 4))
    sims = [simulated_master(floor, m, world, link=Path(link_dir) / m.id) for m in floor.masters]
    ready.put({m.id: f"master://{sim.path}" for m, sim in zip(floor.masters, sims, strict=True)})
    stop.wait()
    for sim in sims:
        sim.close()


def measure(tiles: int, masters: int, cycles: int, link_dir: Path) -> dict[str, float]:
    from roomsense.agents.floor.agent import FloorAgent
    from roomsense.agents.runtime import open_session
    from roomsense.protocol.deployment import parse_deployment

    toml = floor_toml(tiles, masters)
    deployment = parse_deployment(toml)
    floor = deployment.floors[0]
    context = multiprocessing.get_context("spawn")
    ready = context.Queue()
    stop = context.Event()
    child = context.Process(target=serve_sims, args=(toml, str(link_dir / f"{tiles}x{masters}"), ready, stop))
    child.start()
    try:
        specs = ready.get(timeout=30)
        agent = FloorAgent(deployment, floor, specs=specs, students_db=link_dir / "students.sqlite3")
        with open_session(deployment) as session, agent.start(session):
            # Cycles are driven here one after another (not paced by the agent's loop) to time each one.
            agent.cycle()  # warm-up: opens the ports, takes the first slave readings
            durations = []
            for _ in range(cycles):
                agent.cycle()
                durations.append(agent.stats.last_cycle_ms)
            errors = agent.stats.error_readings / agent.stats.readings
            timeouts = sum(stats.timeouts for stats in agent.master_stats().values())
    finally:
        stop.set()
        child.join(10)
    model = floor.model()
    predicted = model.t_cycle_mod([len(m.tiles) for m in floor.masters])
    median = statistics.median(durations)
    p90 = statistics.quantiles(durations, n=10)[-1]
    ratio = median / predicted
    return {"median": median, "p90": p90, "model": predicted, "ratio": ratio, "errors": errors, "timeouts": timeouts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=40)
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_CYCLES} cycles per layout; figures not judged")
    args = parser.parse_args(argv)
    if args.quick:
        args.cycles = QUICK_CYCLES
    import tempfile

    results = {}
    with tempfile.TemporaryDirectory(prefix="roomsense-bench-floor-") as tmp:
        for label, tiles, masters in LAYOUTS:
            results[label] = measure(tiles, masters, args.cycles, Path(tmp))
    print(f"floor scan cycles, {args.cycles} cycles each, 38400 baud, SPI/air 2 Mbps, W = 13, 11.08 % wireless errors")
    print(
        f"{'layout':22} {'median ms':>10} {'p90 ms':>8} {'eq.10 ms':>9} {'measured/model':>15} {'errors':>7} timeouts"
    )
    for label, r in results.items():
        print(
            f"{label:22} {r['median']:10.2f} {r['p90']:8.2f} {r['model']:9.2f} {r['ratio']:15.3f}"
            f" {r['errors']:7.1%} {r['timeouts']:8.0f}"
        )
    one, four = results["48 tiles, 1 master"], results["48 tiles, 4 masters"]
    print(f"48 tiles: 4 parallel masters are {one['median'] / four['median']:.2f}x faster than one")
    within = four["median"] < 100.0
    print(f"48 tiles on 4 masters within T_reader = 100 ms: {'yes' if within else 'NO'} ({four['median']:.2f} ms)")
    return 0 if within or args.quick else 1


if __name__ == "__main__":
    threading.current_thread().name = "bench"
    sys.exit(main())
