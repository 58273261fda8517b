"""The floor agent: scans a floor's tiles cycle after cycle and publishes who stands where.

Each cycle polls every tile once (the paper's reference model); when the floor
has several master circuits, each is scanned by its own thread in parallel and
the cycle lasts as long as the slowest. Cycles start no sooner than one scan
period apart (by default the readers' decode time, so every tile is read once
per new reading). Readings go through :class:`~roomsense.protocol.floor.tracker.OccupancyTracker`
(error frames never become players; hysteresis; moves), tags are mapped to
players through the :class:`~.registry.StudentRegistry`, and per cycle the
agent puts an :class:`~roomsense.protocol.messages.Occupancy` snapshot on
``<prefix>/floor/<floor>/occupancy`` plus one ``PlayerEntered``/``PlayerLeft``
per transition on ``<prefix>/floor/<floor>/events`` (per-floor ``seq``, HLC time).
``<prefix>/floor/<floor>/state`` answers queries with the latest snapshot and counters.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import zenoh

from roomsense.agents.session import put_message, reply_json, stamp
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.floor.config import FloorConfig, MasterConfig
from roomsense.protocol.floor.frame import ErrorCode, TileReading
from roomsense.protocol.floor.latency import LatencyError
from roomsense.protocol.floor.tracker import OccupancyTracker, Transition
from roomsense.protocol.messages import Occupancy, PlayerEntered, PlayerLeft, TileOccupancy

from .errors import FloorError, MasterDisconnected
from .master import MasterDriver, MasterStats
from .registry import StudentRegistry
from .sim import FloorWorld, SimMaster

log = logging.getLogger(__name__)

SIM_SCHEME = "sim-master://"
REGISTRY_REFRESH_S = 2.0


def find_floor(deployment: Deployment, floor_id: str | None = None) -> FloorConfig:
    """The floor with this id (the first one when ``floor_id`` is empty)."""
    if not deployment.floors:
        raise FloorError(f"the deployment {deployment.root or deployment.room!r} has no floors")
    if not floor_id:
        return deployment.floors[0]
    for floor in deployment.floors:
        if floor.id == floor_id:
            return floor
    known = ", ".join(f.id for f in deployment.floors)
    raise FloorError(f"no floor {floor_id!r} in the deployment (known: {known})")


@dataclass(slots=True)
class FloorStats:
    cycles: int = 0
    overruns: int = 0
    events: int = 0
    error_readings: int = 0
    readings: int = 0
    last_cycle_ms: float = 0.0
    cycle_ms: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "events": self.events,
            "readings": self.readings,
            "error_readings": self.error_readings,
            "last_cycle_ms": round(self.last_cycle_ms, 3),
        }


class _MasterScanner:
    """One master: its driver, its tiles, reopening the port with backoff while it is down."""

    def __init__(self, config: MasterConfig, spec: str, floor: FloorConfig) -> None:
        self.config = config
        self.tiles = tuple(config.tiles)
        self.driver = MasterDriver(
            spec, master_id=config.id, w=floor.w, baud=config.baud, timeout_s=floor.poll_timeout_s(config.baud)
        )
        self._retry_at = 0.0
        self._backoff = 0.1

    def scan(self) -> list[TileReading]:
        if not self.driver.is_open:
            now = time.monotonic()
            if now < self._retry_at:
                return [TileReading(tile, error=ErrorCode.DISCONNECTED) for tile in self.tiles]
            try:
                self.driver.open()
                self._backoff = 0.1
                log.info("master %s: open on %s", self.config.id, self.driver.spec)
            except MasterDisconnected as exc:
                self._retry_at = now + self._backoff
                self._backoff = min(self._backoff * 2, 5.0)
                log.warning("%s (retry in %.1f s)", exc, self._backoff)
                return [TileReading(tile, error=ErrorCode.DISCONNECTED) for tile in self.tiles]
        return self.driver.scan(self.tiles)

    def close(self) -> None:
        self.driver.close()


class FloorAgent:
    """Scans one floor and publishes on Zenoh. ``start()`` runs it on a thread; ``close()`` stops it."""

    def __init__(
        self,
        deployment: Deployment,
        floor: FloorConfig,
        session: zenoh.Session,
        registry: StudentRegistry,
        *,
        specs: Mapping[str, str] | None = None,
        world: FloorWorld | None = None,
        seq_base: int | None = None,
    ) -> None:
        if not floor.masters:
            raise FloorError(f"floor {floor.id!r} has no masters: add [[floors.masters]] (see `roomsense floor plan`)")
        self.deployment = deployment
        self.floor = floor
        self.keys = deployment.keys
        self.session = session
        self.registry = registry
        self.world = world
        self.stats = FloorStats()
        self.tracker = OccupancyTracker(
            self._player_of, leave_after=floor.leave_after_cycles, decode_time_s=floor.t_reader_ms / 1000.0
        )
        self._sims: list[SimMaster] = []
        self._scanners: list[_MasterScanner] = []
        # Like an object agent's: counters start at the start time in ms, so a restarted agent's
        # events never repeat a (floor, player, seq) the history store already holds.
        self.seq_base = int(time.time() * 1000) if seq_base is None else seq_base
        self._seq = self.seq_base
        self._tag_map: dict[str, str] = {}
        self._tag_map_at = -1.0
        self._last: Occupancy | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._events_pub = session.declare_publisher(self.keys.floor_events(floor.id))
        self._occupancy_pub = session.declare_publisher(self.keys.floor_occupancy(floor.id))
        self._queryable = session.declare_queryable(self.keys.floor(floor.id, "state"), self._on_query)
        try:
            self._seed_registry()
            self._open_masters(dict(specs or {}))
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ setup

    def _seed_registry(self) -> None:
        for student in self.floor.students:
            self.registry.add(student.id, student.name, student.tags, student.class_name)

    def _open_masters(self, specs: dict[str, str]) -> None:
        for master in self.floor.masters:
            self._warn_if_too_slow(master)
        for index, master in enumerate(self.floor.masters):
            spec = specs.get(master.id, master.spec)
            if spec.startswith(SIM_SCHEME):
                spec = self._start_sim(master, index)
            self._scanners.append(_MasterScanner(master, spec, self.floor))
        if len(self._scanners) > 1:
            self._pool = ThreadPoolExecutor(len(self._scanners), thread_name_prefix=f"floor-{self.floor.id}-master")

    def _warn_if_too_slow(self, master: MasterConfig) -> None:
        """Say so at start when eq. (10) already predicts that a master cannot keep up with the scan period."""
        model = self.floor.model(master.baud)
        period_ms = self.floor.period_s * 1e3
        predicted = model.t_scan_mod(len(master.tiles))
        if predicted <= period_ms:
            return
        try:
            advice = f"the floor needs {model.masters_needed(self.floor.tiles)} masters"
        except LatencyError as exc:
            advice = str(exc)
        log.warning(
            "floor %s: master %s polls %d tiles, %.1f ms by eq. (10), longer than the %.1f ms scan period: %s "
            "(`roomsense floor plan --tiles %d --baud %d`)",
            self.floor.id,
            master.id,
            len(master.tiles),
            predicted,
            period_ms,
            advice,
            self.floor.tiles,
            master.baud,
        )

    def _start_sim(self, master: MasterConfig, index: int) -> str:
        if self.world is None:
            self.world = FloorWorld(self.floor.tiles, self.floor.columns)
            sim = self.floor.sim
            tags = [tag for student in self.floor.students for tag in student.tags[:1]]
            self.world.add_walkers(tags, seed=sim.seed, step_s=sim.step_s, jump=sim.jump, jump_s=sim.jump_s)
        sim = self.floor.sim
        master_sim = SimMaster(
            self.world,
            master.tiles,
            model=self.floor.model(master.baud),
            error_rate=sim.error_rate,
            garble_rate=sim.garble_rate,
            silence_rate=sim.silence_rate,
            pc_overhead_ms=sim.pc_overhead_ms,
            seed=sim.seed * 1000 + index,
            name=f"sim-{self.floor.id}-{master.id}",
        )
        self._sims.append(master_sim)
        return master_sim.path

    # ------------------------------------------------------------ lifetime

    def start(self) -> FloorAgent:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"floor-{self.floor.id}", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for scanner in self._scanners:
            scanner.close()
        for sim in self._sims:
            sim.close()
        for entity in (self._queryable, self._events_pub, self._occupancy_pub):
            try:
                entity.undeclare()
            except Exception:
                log.debug("floor %s: zenoh entity already undeclared", self.floor.id)

    def __enter__(self) -> FloorAgent:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @property
    def simulators(self) -> tuple[SimMaster, ...]:
        """The simulated masters this agent runs for its ``sim-master://`` specs."""
        return tuple(self._sims)

    def master_stats(self) -> dict[str, MasterStats]:
        """Each master's poll counters (timeouts, garbled frames, error frames by code), by master id."""
        return {scanner.config.id: scanner.driver.stats for scanner in self._scanners}

    @property
    def last_occupancy(self) -> Occupancy | None:
        with self._lock:
            return self._last

    # ------------------------------------------------------------ the cycle

    def _run(self) -> None:
        period = self.floor.period_s
        next_start = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_start:
                if self._stop.wait(next_start - now):
                    return
                continue
            try:
                # The scheduled start, not the actual one: cycles are then exactly one period apart for the
                # tracker's duplicate test, whatever the scheduling jitter.
                self.cycle(next_start)
            except Exception:
                log.exception("floor %s: cycle %d failed", self.floor.id, self.stats.cycles)
            next_start += period
            if time.monotonic() > next_start:
                self.stats.overruns += 1
                if self.stats.overruns == 1 or self.stats.overruns % 100 == 0:
                    log.warning(
                        "floor %s: a cycle took %.1f ms, longer than the %.1f ms scan period (%d overruns so far; "
                        "a floor that keeps overrunning needs more masters: `roomsense floor plan`)",
                        self.floor.id,
                        self.stats.last_cycle_ms,
                        period * 1e3,
                        self.stats.overruns,
                    )
                next_start = time.monotonic()

    def scan_once(self) -> tuple[list[TileReading], float]:
        """Poll every tile once (masters in parallel); returns the readings and the cycle's duration in ms."""
        started = time.perf_counter()
        if self._pool is None:
            readings = self._scanners[0].scan()
        else:
            readings = [r for future in [self._pool.submit(s.scan) for s in self._scanners] for r in future.result()]
        return readings, (time.perf_counter() - started) * 1e3

    def cycle(self, now: float | None = None) -> list[Transition]:
        """One scan cycle: poll, track, publish. Returns the cycle's transitions."""
        now = time.monotonic() if now is None else now
        readings, cycle_ms = self.scan_once()
        transitions = self.tracker.update(readings, now)
        errors = sum(1 for r in readings if r.is_error)
        stats = self.stats
        stats.cycles += 1
        stats.readings += len(readings)
        stats.error_readings += errors
        stats.last_cycle_ms = cycle_ms
        stats.cycle_ms.append(cycle_ms)
        if len(stats.cycle_ms) > 1000:
            del stats.cycle_ms[:500]
        for transition in transitions:
            self._publish_event(transition)
        self._publish_occupancy(cycle_ms, errors)
        return transitions

    def _publish_event(self, transition: Transition) -> None:
        unix, hlc, timestamp = stamp(self.session)
        self._seq += 1
        kind = PlayerEntered if transition.kind == "entered" else PlayerLeft
        event = kind(
            object=transition.player,
            seq=self._seq,
            time=unix,
            floor=self.floor.id,
            tile=transition.tile,
            tag=transition.tag,
            hlc=hlc,
        )
        put_message(self._events_pub, "", event, timestamp=timestamp)
        self.stats.events += 1
        log.info("floor %s: %s %s tile %d", self.floor.id, transition.player, transition.kind, transition.tile)

    def _publish_occupancy(self, cycle_ms: float, errors: int) -> None:
        unix, hlc, timestamp = stamp(self.session)
        snapshot = Occupancy(
            floor=self.floor.id,
            seq=self.seq_base + self.stats.cycles,
            time=unix,
            tiles=tuple(TileOccupancy(tile, player, tag) for tile, player, tag in self.tracker.occupancy()),
            cycle_ms=round(cycle_ms, 3),
            errors=errors,
            hlc=hlc,
        )
        with self._lock:
            self._last = snapshot
        put_message(self._occupancy_pub, "", snapshot, timestamp=timestamp)

    # ------------------------------------------------------------ players

    def _player_of(self, tag: str) -> str | None:
        now = time.monotonic()
        age = now - self._tag_map_at
        if age > REGISTRY_REFRESH_S or (tag not in self._tag_map and age > 0.2):
            self._tag_map = self.registry.tag_map()
            self._tag_map_at = now
        player = self._tag_map.get(tag)
        if player is None and self.floor.unknown_tags == "track":
            return f"tag-{tag}"
        return player

    # ------------------------------------------------------------ queries

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            last = self._last
        masters = {master_id: stats.as_dict() for master_id, stats in self.master_stats().items()}
        tracker = self.tracker.stats
        reply_json(
            query,
            self.keys.floor(self.floor.id, "state"),
            {
                "floor": self.floor.id,
                "occupancy": last,
                "stats": self.stats.as_dict(),
                "tracker": {
                    "duplicates": tracker.duplicates,
                    "conflicts": tracker.conflicts,
                    "unknown_tags": sorted(tracker.unknown),
                },
                "masters": masters,
            },
        )
