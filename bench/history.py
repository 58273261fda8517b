"""History store throughput and query latency (SQLite).

Run by hand: ``.venv/bin/python bench/history.py [--rows 200000] [--runs 5]``; ``--quick`` runs the same
paths at tiny sizes in a few seconds (a test runs it so the benchmark cannot silently break).

* ``backend write``: pre-built pose rows written with the store's batch size
  (``[history] batch_rows``, 2000) in one transaction per batch, WAL, synchronous=NORMAL.
* ``end to end``: a publisher in another process (spawned) puts Pose samples
  on Zenoh, stamped and with each object's liveliness token declared, as an
  object agent does; the history agent in this process receives, validates,
  decodes, batches and commits them; rows per second from first sample to last
  commit, with validation and without it (the ingest's admission switched
  off), in alternating runs.
* ``validation``: what the admission costs per pose on its own, decoded as the
  store decodes (``bench/validation.py``).
* ``trajectory``: one object's hour at 10 Hz (36,000 poses) among 360,000
  rows, answered by the query code (rows format: SQLite covering-index scan
  plus JSON encoding), and through Zenoh from a plain client for comparison
  (``--points`` sets the poses per object).

Figures are medians of ``--runs`` runs; the machine is shared, so compare the ratios.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.history.ingest import LivePose
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.records import pose_row
from roomsense.agents.runtime import open_session
from roomsense.protocol import codec
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import Pose

sys.path.insert(0, str(Path(__file__).resolve().parent))
from validation import Sample, cost_per_sample, hlc_at  # bench/validation.py, beside this file

OBJECTS = 20


def deployment_text(endpoint: str) -> str:
    return (
        f'site = "bench"\nroom = "hist"\n[zenoh]\nconnect = ["{endpoint}"]\n[kqml]\nenabled = false\n'
        "[validation]\nad_hoc_objects = true\n"
    )


def pose(object_id: str, seq: int, t: float) -> Pose:
    return Pose(
        object=object_id,
        seq=seq,
        time=t,
        x=100.0 + seq % 300,
        y=50.0 + seq % 170,
        heading=float(seq % 360),
        sigma_xy=2.5,
        sigma_heading=1.5,
        readers=("R1", "R2", "R3", "R4"),
        estimator="rigid",
        hlc="7d2a5c3e9f000000/0a1b2c3d4e5f6789",
    )


def bench_write(rows: int, batch: int) -> float:
    built = []
    for n in range(rows):
        p = pose(f"o{n % 10}", n, 1000.0 + n * 0.01)
        built.append(pose_row(p, codec.encode(p), p.time + 0.001))
    with tempfile.TemporaryDirectory() as folder:
        backend = SqliteBackend(f"sqlite:///{folder}/h.sqlite3")
        started = time.perf_counter()
        for i in range(0, rows, batch):
            backend.write(built[i : i + batch])
        elapsed = time.perf_counter() - started
        backend.close()
    return rows / elapsed


def live_poses(count: int) -> list[Pose]:
    """``count`` poses of :data:`OBJECTS` objects, each numbered on from an agent start ``count`` ms ago."""
    base = int(time.time() * 1000) - count
    return [pose(f"o{n % OBJECTS}", base + n // OBJECTS, time.time()) for n in range(count)]


def publisher(endpoint: str, count: int, ready: mp.Event, go: mp.Event) -> None:  # type: ignore[type-arg]
    deployment = parse_deployment(deployment_text(endpoint))
    payloads = [(p.object, codec.encode(p)) for p in live_poses(count)]
    encoding = codec.encoding_for(pose("x", 0, 0.0))
    with open_session(deployment) as session:
        pubs = {
            o: session.declare_publisher(
                f"bench/hist/objects/{o}/pose", encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK
            )
            for o in {o for o, _ in payloads}
        }
        tokens = [session.liveliness().declare_token(f"bench/hist/agents/object/{o}") for o in pubs]
        ready.set()
        go.wait()
        for object_id, payload in payloads:
            pubs[object_id].put(payload, timestamp=session.new_timestamp())  # stamped, as every agent's sample is
        time.sleep(1.0)
        for pub in pubs.values():
            pub.undeclare()
        for token in tokens:
            token.undeclare()


def bench_end_to_end(endpoint: str, count: int, validate: bool = True) -> float:
    deployment = parse_deployment(deployment_text(endpoint))
    ctx = mp.get_context("spawn")
    ready, go = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=publisher, args=(endpoint, count, ready, go))
    proc.start()
    with tempfile.TemporaryDirectory() as folder:
        backend = SqliteBackend(f"sqlite:///{folder}/h.sqlite3")
        store = HistoryAgent(deployment, backend, backfill=False)
        if not validate:
            store.ingest.admission = None  # samples stored as they come: the comparison's other side
        with open_session(deployment) as session, store.start(session):
            ready.wait(60)
            time.sleep(0.5)
            go.set()
            first = None
            while store.inserted + store.garbage.total < count:  # a refused sample is never inserted
                if first is None and store.ingest.received:
                    first = time.perf_counter()
                time.sleep(0.001)
                if first is not None and time.perf_counter() - first > 120:
                    break
            elapsed = time.perf_counter() - (first or time.perf_counter())
            inserted = store.inserted
            refused = store.garbage.total
        backend.close()
    proc.join(30)
    if refused:
        print(f"  ({refused} samples refused: {dict(store.garbage.by_reason)})")
    return inserted / max(elapsed, 1e-9)


def bench_trajectory(endpoint: str, runs: int, points: int) -> tuple[float, float, float, float]:
    deployment = parse_deployment(deployment_text(endpoint))
    hour = points * 0.1
    with tempfile.TemporaryDirectory() as folder:
        backend = SqliteBackend(f"sqlite:///{folder}/h.sqlite3")
        start = 1_765_000_000.0
        for k in range(10):
            rows = []
            for n in range(points):
                p = pose(f"walker{k}", n, start + n * 0.1)
                rows.append(pose_row(p, codec.encode(p), p.time))
            for i in range(0, len(rows), 2000):
                backend.write(rows[i : i + 2000])
        queries = HistoryQueries(backend)
        params = {"from": str(start), "to": str(start + hour)}

        def timed(fmt: str) -> float:
            samples = []
            for _ in range(runs):
                t0 = time.perf_counter()
                body = queries.answer(["objects", "walker3", "trajectory"], {**params, "format": fmt})
                samples.append(time.perf_counter() - t0)
            assert len(body) > 30 * points
            return statistics.median(samples) * 1000

        rows_ms, columns_ms, poses_ms = timed("rows"), timed("columns"), timed("poses")
        with (
            open_session(deployment) as session,
            HistoryAgent(deployment, backend, backfill=False).start(session),
            open_session(deployment) as client,
        ):
            selector = f"bench/hist/history/objects/walker3/trajectory?from={start};to={start + hour}"
            samples = []
            for _ in range(runs):
                t0 = time.perf_counter()
                replies = [r for r in client.get(selector, timeout=10.0) if r.ok is not None]
                samples.append(time.perf_counter() - t0)
                assert replies and f'"count":{points}'.encode() in replies[0].ok.payload.to_bytes()
            zenoh_ms = statistics.median(samples) * 1000
        backend.close()
    return rows_ms, columns_ms, poses_ms, zenoh_ms


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=200_000)
    parser.add_argument("--batch", type=int, default=2000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--e2e-rows", type=int, default=200_000)
    parser.add_argument("--points", type=int, default=36_000, help="poses per object in the trajectory table")
    parser.add_argument("--quick", action="store_true", help="the same paths at tiny sizes, in a few seconds")
    args = parser.parse_args()
    if args.quick:
        args.rows, args.runs, args.e2e_rows, args.points = 4_000, 1, 2_000, 600
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from support.network import free_port, loopback_config

    writes = [bench_write(args.rows, args.batch) for _ in range(args.runs)]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(loopback_config("router", listen=[endpoint])):
        e2e, unchecked = [], []
        for _ in range(max(1, args.runs // 2)):  # alternating: the machine's load falls on both alike
            e2e.append(bench_end_to_end(endpoint, args.e2e_rows))
            unchecked.append(bench_end_to_end(endpoint, args.e2e_rows, validate=False))
        rows_ms, columns_ms, poses_ms, zenoh_ms = bench_trajectory(endpoint, max(args.runs, 7), args.points)
    samples = [Sample(p.object, codec.encode(p), hlc_at(p.time)) for p in live_poses(min(args.e2e_rows, 50_000))]
    plain_us, checked_us = cost_per_sample(parse_deployment(deployment_text("tcp/127.0.0.1:7447")), samples, LivePose)
    write_rate, e2e_rate, unchecked_rate = (
        statistics.median(writes),
        statistics.median(e2e),
        statistics.median(unchecked),
    )
    print(f"runs {args.runs} (medians), batch {args.batch} rows, SQLite WAL synchronous=NORMAL")
    print(f"backend write:                     {write_rate:10,.0f} rows/s")
    ratio = e2e_rate / write_rate
    print(f"end to end (Zenoh → decode → commit): {e2e_rate:7,.0f} rows/s  (ratio to backend write {ratio:.2f})")
    print(
        f"end to end without validation:        {unchecked_rate:7,.0f} rows/s  (validated / without"
        f" {e2e_rate / unchecked_rate:.2f})"
    )
    print(
        f"validation per pose: {checked_us - plain_us:.2f} µs"
        f" (decode alone {plain_us:.2f} µs, decode + validation {checked_us:.2f} µs)"
    )
    points = f"{args.points:,} points"
    print(f"trajectory {points}, rows:    {rows_ms:8.1f} ms")
    print(f"trajectory {points}, columns: {columns_ms:8.1f} ms")
    print(f"trajectory {points}, poses:   {poses_ms:8.1f} ms  (full Pose JSON)")
    print(f"trajectory through a Zenoh get:    {zenoh_ms:8.1f} ms  (rows format, plain client)")
    print(
        f"targets: ≥ 100,000 rows/s {'met' if write_rate >= 100_000 else 'NOT met'};"
        f" {args.points:,}-point trajectory ≤ 50 ms {'met' if rows_ms <= 50 else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
