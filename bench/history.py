"""History store throughput and query latency (SQLite or PostgreSQL), for one room and for a building.

Run by hand: ``.venv/bin/python bench/history.py [--rows 200000] [--runs 5] [--rooms 3] [--db postgresql://…]``;
``--quick`` runs the same paths at tiny sizes in a few seconds (a test runs it so the benchmark cannot
silently break). ``--db`` takes the database of the write and end-to-end figures (default: SQLite files in
a temporary folder; a PostgreSQL URL gets a fresh schema per run, dropped after it).

* ``backend write``: pre-built pose rows written with the store's batch size
  (``[history] batch_rows``, 2000) in one transaction per batch, WAL, synchronous=NORMAL.
* ``end to end``: a publisher in another process (spawned) puts Pose samples
  on Zenoh, stamped and with each object's liveliness token declared, as an
  object agent does; the history agent in this process receives, validates,
  decodes, batches and commits them; rows per second from first sample to last
  commit, with validation and without it (the ingest's admission switched
  off), in alternating runs.
* ``building``: the same rows over ``--rooms`` rooms: a building router and one
  router per room linked to it, the publisher process with one session per
  room's router (the objects shared out over the rooms), and the building's one
  store (``--room building``: one site-wide subscription) on the building
  router, two router hops from the publisher; beside it, in alternating runs,
  the one room of ``end to end`` (one hop).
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
import os
import statistics
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends import HistoryBackend, open_backend
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.history.ingest import LivePose
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.records import pose_row
from roomsense.agents.history.scope import HistoryScope
from roomsense.agents.runtime import open_router, open_session
from roomsense.protocol import codec
from roomsense.protocol.building import parse_building
from roomsense.protocol.deployment import Deployment, parse_deployment
from roomsense.protocol.messages import Pose

sys.path.insert(0, str(Path(__file__).resolve().parent))
from validation import Sample, cost_per_sample, hlc_at  # bench/validation.py, beside this file

OBJECTS = 20
QUIET_S = 3.0
"""An end-to-end run ends when every sample is stored, or when nothing more was stored for this long."""


def deployment_text(endpoint: str) -> str:
    return (
        f'site = "bench"\nroom = "hist"\n[zenoh]\nconnect = ["{endpoint}"]\n[kqml]\nenabled = false\n'
        "[validation]\nad_hoc_objects = true\n"
    )


def building_text(building_endpoint: str, room_endpoints: list[str]) -> str:
    """Site ``bench``: rooms ``r0`` … with their routers, linked to the building router."""
    rooms = "".join(
        f'\n[[rooms]]\nid = "r{i}"\nrouter_listen = ["{endpoint}"]\nkqml = {{ enabled = false }}\n'
        for i, endpoint in enumerate(room_endpoints)
    )
    return (
        f'site = "bench"\n[zenoh]\nrouter_listen = ["{building_endpoint}"]\nconnect = ["{building_endpoint}"]\n'
        f"[kqml]\nenabled = false\n[validation]\nad_hoc_objects = true\n{rooms}"
    )


class Database:
    """Where a run stores: a fresh SQLite file in ``folder``, or a fresh schema of a PostgreSQL server."""

    def __init__(self, url: str | None) -> None:
        self.url = url
        self._schemas: list[str] = []
        self._folder = tempfile.TemporaryDirectory()
        self._count = 0

    @property
    def kind(self) -> str:
        return "SQLite WAL synchronous=NORMAL" if self.url is None else "PostgreSQL"

    def open(self) -> HistoryBackend:
        self._count += 1
        if self.url is None:
            return SqliteBackend(f"sqlite:///{self._folder.name}/h{self._count}.sqlite3")
        import psycopg

        schema = f"roomsense_bench_{os.getpid()}_{self._count}"
        with psycopg.connect(self.url, autocommit=True) as admin:
            admin.execute(f"CREATE SCHEMA {schema}")
        self._schemas.append(schema)
        separator = "&" if "?" in self.url else "?"
        return open_backend(f"{self.url}{separator}options=-csearch_path%3D{schema}")

    def close(self) -> None:
        if self._schemas:
            import psycopg

            with psycopg.connect(self.url, autocommit=True) as admin:
                for schema in self._schemas:
                    admin.execute(f"DROP SCHEMA {schema} CASCADE")
        self._folder.cleanup()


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


def bench_write(rows: int, batch: int, database: Database) -> float:
    built = []
    for n in range(rows):
        p = pose(f"o{n % 10}", n, 1000.0 + n * 0.01)
        built.append(pose_row(p, codec.encode(p), p.time + 0.001))
    backend = database.open()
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


def publisher(
    rooms: list[tuple[str, str]],
    count: int,
    ready: mp.Event,  # type: ignore[type-arg]
    go: mp.Event,  # type: ignore[type-arg]
) -> None:
    """Puts ``count`` poses of :data:`OBJECTS` objects, each object in one of ``rooms`` (endpoint, room) in turn,
    through a session to that room's endpoint: one thread, so the offered load is the same for any rooms."""
    payloads = [(p.object, codec.encode(p)) for p in live_poses(count)]
    encoding = codec.encoding_for(pose("x", 0, 0.0))
    with ExitStack() as opened:
        sessions = {
            endpoint: opened.enter_context(open_session(parse_deployment(deployment_text(endpoint))))
            for endpoint, _ in rooms
        }
        pubs, tokens = {}, []
        for n in range(OBJECTS):
            endpoint, room = rooms[n % len(rooms)]
            session = sessions[endpoint]
            key = f"bench/{room}/objects/o{n}/pose"
            block = zenoh.CongestionControl.BLOCK
            pubs[f"o{n}"] = (session.declare_publisher(key, encoding=encoding, congestion_control=block), session)
            tokens.append(session.liveliness().declare_token(f"bench/{room}/agents/object/o{n}"))
        # The store's subscription reaches each room's router a moment after the store sees the tokens: a sample
        # put before would be dropped there, for want of a route.
        deadline = time.monotonic() + 30
        while not all(pub.matching_status.matching for pub, _ in pubs.values()) and time.monotonic() < deadline:
            time.sleep(0.02)
        ready.set()
        go.wait()
        for object_id, payload in payloads:
            pub, session = pubs[object_id]
            pub.put(payload, timestamp=session.new_timestamp())  # stamped, as every agent's sample is
        time.sleep(1.0)
        for pub, _ in pubs.values():
            pub.undeclare()
        for token in tokens:
            token.undeclare()


def bench_end_to_end(endpoint: str, count: int, database: Database, validate: bool = True) -> float:
    deployment = parse_deployment(deployment_text(endpoint))
    return _store_rate(deployment, None, [(endpoint, "hist")], count, database, validate=validate)


def bench_building(building_endpoint: str, room_endpoints: list[str], count: int, database: Database) -> float:
    """The building's one store on the building router, the objects shared out over the rooms' routers."""
    building = parse_building(building_text(building_endpoint, room_endpoints))
    scope = HistoryScope.building(building)
    rooms = [(endpoint, f"r{i}") for i, endpoint in enumerate(room_endpoints)]
    return _store_rate(scope.view, scope, rooms, count, database)


def _store_rate(
    deployment: Deployment,
    scope: HistoryScope | None,
    rooms: list[tuple[str, str]],
    count: int,
    database: Database,
    *,
    validate: bool = True,
) -> float:
    """Rows per second from the first sample the store got to its last commit, ``count`` poses put by one
    publisher process over ``rooms`` (endpoint, room)."""
    ctx = mp.get_context("spawn")
    ready, go = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=publisher, args=(rooms, count, ready, go))
    proc.start()
    backend = database.open()
    store = HistoryAgent(deployment, backend, backfill=False, scope=scope)
    if not validate:
        store.ingest.admission = None  # samples stored as they come: the comparison's other side
    with open_session(deployment) as session, store.start(session):
        ready.wait(60)
        # Every publisher's tokens seen by the store (through the routers) before the first sample.
        admission = store.ingest.admission
        deadline = time.monotonic() + 30
        while admission is not None and len(admission.sources) < OBJECTS and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        go.set()
        first = None
        last, last_change = 0, time.perf_counter()
        give_up = last_change + 120.0
        while store.inserted + store.garbage.total < count:  # a refused sample is never inserted
            now = time.perf_counter()
            if now > give_up:
                break
            if first is None and store.ingest.received:
                first = now
            if store.inserted != last:
                last, last_change = store.inserted, now
            elif first is not None and now - last_change > QUIET_S:
                break  # samples lost on the way: the rate is of what was stored, until it was
            time.sleep(0.001)
        ended = last_change if store.inserted + store.garbage.total < count else time.perf_counter()
        elapsed = ended - (first or ended)
        inserted = store.inserted
        refused = store.garbage.total
        held = store.ingest.validation_stats().get("held", 0)
        received, dropped = store.ingest.received, store.ingest.dropped
    backend.close()
    proc.join(30)
    if refused:
        print(f"  ({refused} samples refused: {dict(store.garbage.by_reason)})")
    if inserted + refused < count:
        print(
            f"  ({count - inserted - refused} of {count} samples never stored: {received} received, {dropped} dropped,"
            f" {held} held; nothing more came in {QUIET_S:g} s)"
        )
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
    parser.add_argument("--rooms", type=int, default=3, help="rooms of the building figures (0: none)")
    parser.add_argument("--db", metavar="URL", help="postgresql://… for the write and end-to-end figures")
    parser.add_argument("--quick", action="store_true", help="the same paths at tiny sizes, in a few seconds")
    args = parser.parse_args()
    if args.quick:
        args.rows, args.runs, args.e2e_rows, args.points = 4_000, 1, 2_000, 600
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from support.network import free_port, loopback_config

    database = Database(args.db)
    try:
        writes = [bench_write(args.rows, args.batch, database) for _ in range(args.runs)]
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        with zenoh.open(loopback_config("router", listen=[endpoint])):
            e2e, unchecked = [], []
            for _ in range(max(1, args.runs // 2)):  # alternating: the machine's load falls on both alike
                e2e.append(bench_end_to_end(endpoint, args.e2e_rows, database))
                unchecked.append(bench_end_to_end(endpoint, args.e2e_rows, database, validate=False))
            rows_ms, columns_ms, poses_ms, zenoh_ms = bench_trajectory(endpoint, max(args.runs, 7), args.points)
            one_room, building = [], []
            if args.rooms > 0:
                building_endpoint = f"tcp/127.0.0.1:{free_port()}"
                rooms = [f"tcp/127.0.0.1:{free_port()}" for _ in range(args.rooms)]
                view = parse_building(building_text(building_endpoint, rooms))
                with ExitStack() as routers:
                    routers.enter_context(open_router(view.site_view()))
                    for room in view.rooms:
                        routers.enter_context(open_router(view.room(room.id)))
                    for _ in range(max(1, args.runs // 2)):  # alternating, as above
                        one_room.append(bench_end_to_end(endpoint, args.e2e_rows, database))
                        building.append(bench_building(building_endpoint, rooms, args.e2e_rows, database))
    finally:
        database.close()
    samples = [Sample(p.object, codec.encode(p), hlc_at(p.time)) for p in live_poses(min(args.e2e_rows, 50_000))]
    plain_us, checked_us = cost_per_sample(parse_deployment(deployment_text("tcp/127.0.0.1:7447")), samples, LivePose)
    write_rate, e2e_rate, unchecked_rate = (
        statistics.median(writes),
        statistics.median(e2e),
        statistics.median(unchecked),
    )
    print(f"runs {args.runs} (medians), batch {args.batch} rows, {database.kind}")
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
    if args.rooms > 0:
        one, whole = statistics.median(one_room), statistics.median(building)
        print(
            f"one room (one hop): {one:7,.0f} rows/s  | the building's store over {args.rooms} rooms"
            f" (two hops): {whole:7,.0f} rows/s"
            f"  (building / one room {whole / one:.2f})"
        )
    points = f"{args.points:,} points (SQLite)"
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
