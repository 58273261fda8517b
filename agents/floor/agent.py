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

Masters are devices of the registry (``master:///dev/ttyUSB0``, ``sim://`` …), opened
with the floor as their owner and the agent's :class:`~roomsense.agents.runtime.devices.DeviceScope`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roomsense.agents.runtime import Agent, Bus, Request, reply_json
from roomsense.agents.runtime.devices import DeviceContext, DeviceScope, open_device
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.floor.config import FloorConfig, MasterConfig
from roomsense.protocol.floor.frame import TileReading
from roomsense.protocol.floor.latency import LatencyError
from roomsense.protocol.floor.tracker import OccupancyTracker, Transition
from roomsense.protocol.messages import Occupancy, PlayerEntered, PlayerLeft, TileOccupancy

from .errors import FloorError
from .master import MasterDriver, MasterStats
from .registry import StudentRegistry, registry_path
from .scanner import MasterScanner

log = logging.getLogger(__name__)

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

    def as_dict(self) -> dict[str, object]:
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "events": self.events,
            "readings": self.readings,
            "error_readings": self.error_readings,
            "last_cycle_ms": round(self.last_cycle_ms, 3),
        }


class FloorAgent(Agent):
    """Scans one floor and publishes on Zenoh; its agent id is the floor's id.

    ``specs`` replace masters' specs by master id. ``students_db`` is the registry file as
    written (default: the floor's ``students_db``, relative to the deployment's folder).
    ``scope`` is what the floor's devices share (the world of a simulated floor, see
    :func:`~.sim.floor_world`); the agent closes it at its end.
    """

    kind = "floor"

    def __init__(
        self,
        deployment: Deployment,
        floor: FloorConfig,
        *,
        specs: Mapping[str, str] | None = None,
        students_db: str | Path | None = None,
        scope: DeviceScope | None = None,
    ) -> None:
        if not floor.masters:
            raise FloorError(f"floor {floor.id!r} has no masters: add [[floors.masters]] (see `roomsense floor plan`)")
        super().__init__(deployment, floor.id)
        self.floor = floor
        self.specs = dict(specs or {})
        self.registry_path = Path(students_db) if students_db else registry_path(deployment, floor)
        self.scope = scope or DeviceScope()
        self.stats = FloorStats()
        self.tracker = OccupancyTracker(
            self._player_of, leave_after=floor.leave_after_cycles, decode_time_s=floor.t_reader_ms / 1000.0
        )
        # Like an object agent's: counters start at the start time in ms, so a restarted agent's
        # events never repeat a (floor, player, seq) the history store already holds.
        self.seq_base = int(time.time() * 1000)
        self._seq = self.seq_base
        self.registry: StudentRegistry | None = None
        self._scanners: list[MasterScanner] = []
        self._pool: ThreadPoolExecutor | None = None
        self._tag_map: dict[str, str] = {}
        self._tag_map_at = -1.0
        self._last: Occupancy | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------ the agent's hooks

    def declare(self, bus: Bus) -> None:
        self.registry = StudentRegistry(self.registry_path)
        for student in self.floor.students:
            self.registry.add(student.id, student.name, student.tags, student.class_name)
        for master in self.floor.masters:
            self._warn_if_too_slow(master)
        self._scanners = [self._open_master(master) for master in self.floor.masters]
        if len(self._scanners) > 1:
            self._pool = ThreadPoolExecutor(len(self._scanners), thread_name_prefix=f"floor-{self.floor.id}-master")
        bus.serve(self.keys.floor(self.floor.id, "state"), self._answer_state)

    def run(self, stop: threading.Event) -> None:
        period = self.floor.period_s
        next_start = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if now < next_start:
                if stop.wait(next_start - now):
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
                self._overran(period)
                next_start = time.monotonic()

    def quiesce(self) -> None:
        """A clean stop: everyone on the floor leaves it now, so no tile counts the time the floor is off."""
        for tile, player, tag in self.tracker.occupancy():
            self._publish(PlayerLeft, player, tile, tag)

    def stop(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for scanner in self._scanners:
            scanner.close()
        self.scope.close()
        if self.registry is not None:
            self.registry.close()
            self.registry = None

    def describe(self) -> str:
        masters = "; ".join(f"{s.config.id}: {len(s.tiles)} tiles, {s.spec} on {s.driver.url}" for s in self._scanners)
        return (
            f"floor agent {self.floor.id} on {self.keys.floor(self.floor.id)} "
            f"({masters}; students in {self.registry_path})"
        )

    # ------------------------------------------------------------ masters

    def _open_master(self, master: MasterConfig) -> MasterScanner:
        spec = self.specs.get(master.id, master.spec)
        context = DeviceContext(
            name=master.id, deployment=self.deployment, owner=self.floor, config=master, scope=self.scope
        )
        # Lazy: a master that is not plugged in yet reads as DISCONNECTED until the scanner reopens it.
        driver: MasterDriver = open_device("master", spec, context, lazy=True)
        return MasterScanner(master, spec, driver)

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

    def _overran(self, period: float) -> None:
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

    @property
    def masters(self) -> dict[str, MasterDriver]:
        """Each master's driver, by master id."""
        return {scanner.config.id: scanner.driver for scanner in self._scanners}

    def master_stats(self) -> dict[str, MasterStats]:
        """Each master's poll counters (timeouts, garbled frames, error frames by code), by master id."""
        return {scanner.config.id: scanner.driver.stats for scanner in self._scanners}

    @property
    def last_occupancy(self) -> Occupancy | None:
        with self._lock:
            return self._last

    # ------------------------------------------------------------ the cycle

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
        for transition in transitions:
            self._publish_event(transition)
        self._publish_occupancy(cycle_ms, errors)
        return transitions

    def _publish_event(self, transition: Transition) -> None:
        kind = PlayerEntered if transition.kind == "entered" else PlayerLeft
        self._publish(kind, transition.player, transition.tile, transition.tag)

    def _publish(self, kind: type[PlayerEntered | PlayerLeft], player: str, tile: int, tag: str) -> None:
        unix, hlc, timestamp = self.bus.stamp()
        self._seq += 1
        event = kind(object=player, seq=self._seq, time=unix, floor=self.floor.id, tile=tile, tag=tag, hlc=hlc)
        self.bus.put(self.keys.floor_events(self.floor.id), event, timestamp=timestamp)
        self.stats.events += 1
        log.info("floor %s: %s %s tile %d", self.floor.id, player, event.__struct_config__.tag, tile)

    def _publish_occupancy(self, cycle_ms: float, errors: int) -> None:
        unix, hlc, timestamp = self.bus.stamp()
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
        self.bus.put(self.keys.floor_occupancy(self.floor.id), snapshot, timestamp=timestamp)

    # ------------------------------------------------------------ players

    def _player_of(self, tag: str) -> str | None:
        now = time.monotonic()
        age = now - self._tag_map_at
        if self.registry is not None and (age > REGISTRY_REFRESH_S or (tag not in self._tag_map and age > 0.2)):
            self._tag_map = self.registry.tag_map()
            self._tag_map_at = now
        player = self._tag_map.get(tag)
        if player is None and self.floor.unknown_tags == "track":
            return f"tag-{tag}"
        return player

    # ------------------------------------------------------------ queries

    def _answer_state(self, request: Request) -> None:
        """The state on the floor's own key (the query may have named it with wildcards)."""
        reply_json(request.query, self.keys.floor(self.floor.id, "state"), self.state())

    def state(self) -> dict[str, Any]:
        """The last occupancy and every counter, as the ``state`` queryable answers them."""
        tracker = self.tracker.stats
        return {
            "floor": self.floor.id,
            "occupancy": self.last_occupancy,
            "stats": self.stats.as_dict(),
            "tracker": {
                "duplicates": tracker.duplicates,
                "conflicts": tracker.conflicts,
                "unknown_tags": sorted(tracker.unknown),
            },
            "masters": {master_id: stats.as_dict() for master_id, stats in self.master_stats().items()},
        }
