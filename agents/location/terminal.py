"""Terminal agents: a reader-carrying terminal over a tag grid that gets located.

In ``server`` mode (network-based) the terminal publishes each TagList on
``<prefix>/location/<terminal>/taglist`` and listens for its LocationEstimate; in ``user`` mode
(the paper's user-based alternative) it holds the tag repository itself, estimates its own
position and publishes the LocationEstimate and its Pose. A ``sim://`` terminal walks its grid and
reads it with the interference simulator's single-user physics
(:class:`~roomsense.agents.sim.interference.ReaderModel`); any other spec is a real reader driver
(:class:`~.hardware.ReaderTerminal`).
"""

from __future__ import annotations

import logging
import math
import threading
import time

import msgspec
import numpy as np
import zenoh

from roomsense.agents.session import SampleWorker, decode_sample, put_message, stamp
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import ProtocolError
from roomsense.protocol.location.config import TagGridConfig, TerminalConfig
from roomsense.protocol.location.estimator import LocationEstimator, path_loss_model
from roomsense.protocol.location.readermodel import ReaderModel
from roomsense.protocol.location.repository import TagRepository
from roomsense.protocol.messages import DetectedTag, LocationEstimate, TagList

from .errors import LocationAgentError
from .hardware import ReaderTerminal
from .publish import publish_estimate
from .repository import grid_of_terminal, load_estimator

log = logging.getLogger(__name__)
CM_PER_M = 100.0


class SimulatedTerminal:
    """Walks random waypoints over its grid's extent at ``speed_cm_s`` and reads the grid's tags."""

    def __init__(
        self, terminal: TerminalConfig, grid: TagGridConfig, repository: TagRepository, *, seed: int | None = None
    ) -> None:
        self.terminal = terminal
        self.ids, xy = repository.arrays(grid.id)
        if not self.ids:
            raise LocationAgentError(f"terminal {terminal.id!r}: tag grid {grid.id!r} has no tags")
        sim = terminal.sim
        self.rng = np.random.default_rng(sim.seed if seed is None else seed)
        self.reader = ReaderModel(
            xy / CM_PER_M,
            read_range=sim.read_range_cm / CM_PER_M,
            fading_var_db=sim.fading_var_db,
            doi=sim.doi,
            miss=sim.miss,
            path_loss=path_loss_model(grid.path_loss),
            seed=self.rng,
        )
        self.low = xy.min(axis=0)
        self.high = xy.max(axis=0)
        self.position = self._random_point()
        self.waypoint = self._random_point()

    def _random_point(self) -> np.ndarray:
        return self.rng.uniform(self.low, self.high)

    def step(self, dt: float) -> tuple[float, float]:
        """Move ``dt`` seconds towards the waypoint (a new one when reached); the new position in cm."""
        remaining = self.terminal.sim.speed_cm_s * dt
        while remaining > 0:
            delta = self.waypoint - self.position
            distance = float(math.hypot(*delta))
            if distance <= remaining:
                self.position = self.waypoint
                self.waypoint = self._random_point()
                remaining -= distance
                if distance == 0.0:
                    break
            else:
                self.position = self.position + delta * (remaining / distance)
                remaining = 0.0
        return float(self.position[0]), float(self.position[1])

    def scan(self, seq: int, now: float, hlc: str = "") -> TagList:
        """One read of the grid from the current position."""
        index, rss = self.reader.read(tuple(self.position / CM_PER_M))
        tags = tuple(DetectedTag(tag=self.ids[i], rss=round(float(r), 2)) for i, r in zip(index, rss, strict=True))
        return TagList(terminal=self.terminal.id, seq=seq, time=now, tags=tags, hlc=hlc)


class TerminalAgent:
    """One terminal: scans at ``scan_hz``, then publishes its TagList (server mode) or its own estimate (user mode)."""

    def __init__(
        self,
        deployment: Deployment,
        terminal: TerminalConfig,
        session: zenoh.Session,
        *,
        mode: str | None = None,
        estimator: LocationEstimator | None = None,
        seed: int | None = None,
        simulate: bool = False,
        fmt: codec.Format = "json",
    ) -> None:
        self.deployment = deployment
        self.keys = deployment.keys
        self.terminal = terminal
        self.session = session
        self.mode = mode or terminal.mode
        if self.mode not in ("server", "user"):
            raise LocationAgentError(f"terminal {terminal.id!r}: mode {self.mode!r} is not 'server' or 'user'")
        self.estimator = estimator or load_estimator(deployment)
        grid = grid_of_terminal(deployment, terminal)
        self.device: SimulatedTerminal | ReaderTerminal
        if simulate or terminal.spec.startswith("sim:"):
            self.device = SimulatedTerminal(terminal, grid, self.estimator.repository, seed=seed)
        else:
            self.device = ReaderTerminal(terminal, terminal.spec)
        self.fmt = fmt
        self.seq = 0
        self.last_estimate: LocationEstimate | None = None
        self.estimates = 0
        self.failures = 0
        self._estimate_ready = threading.Condition()
        self._worker: SampleWorker | None = None
        self._subscriber: zenoh.Subscriber | None = None

    def __enter__(self) -> TerminalAgent:
        if self.mode == "server":
            self._worker = SampleWorker(self._on_estimate, name=f"terminal-{self.terminal.id}")
            self._subscriber = self.session.declare_subscriber(
                self.keys.location(self.terminal.id, "estimate"), self._worker
            )
        return self

    def __exit__(self, *_exc: object) -> None:
        if isinstance(self.device, ReaderTerminal):
            self.device.close()
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        estimate = decode_sample(sample, LocationEstimate)
        with self._estimate_ready:
            self.last_estimate = estimate
            self.estimates += 1
            self._estimate_ready.notify_all()

    def wait_for_estimates(self, count: int, timeout: float = 5.0) -> bool:
        """Block until ``count`` estimates arrived in total (server mode); False on timeout."""
        with self._estimate_ready:
            return self._estimate_ready.wait_for(lambda: self.estimates >= count, timeout)

    def scan_once(self, dt: float | None = None) -> TagList:
        """Move, read and publish once; returns the TagList read."""
        self.device.step(1.0 / self.terminal.sim.scan_hz if dt is None else dt)
        self.seq += 1
        read = self.device.scan(self.seq, 0.0)
        now, hlc, timestamp = stamp(self.session)
        taglist = msgspec.structs.replace(read, time=now, hlc=hlc)
        if self.mode == "server":
            put_message(
                self.session,
                self.keys.location(self.terminal.id, "taglist"),
                taglist,
                fmt=self.fmt,
                timestamp=timestamp,
            )
            return taglist
        try:
            estimate = self.estimator.estimate(taglist, self.terminal.algorithm)
        except ProtocolError as exc:
            self.failures += 1
            log.info("terminal %s: no fix at seq %d: %s", self.terminal.id, self.seq, exc)
            return taglist
        with self._estimate_ready:
            self.last_estimate = publish_estimate(
                self.session, self.keys, estimate, room=self.deployment.room, fmt=self.fmt
            )
            self.estimates += 1
            self._estimate_ready.notify_all()
        return taglist

    def run(self, stop: threading.Event, *, duration_s: float | None = None) -> None:
        """Scan at ``scan_hz`` until ``stop`` is set (or ``duration_s`` passed)."""
        period = 1.0 / self.terminal.sim.scan_hz
        deadline = None if duration_s is None else time.monotonic() + duration_s
        next_at = time.monotonic()
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            try:
                self.scan_once(period)
            except Exception:
                self.failures += 1
                log.exception("terminal %s: scan %d failed; going on", self.terminal.id, self.seq)
            next_at = max(next_at + period, time.monotonic() - period)
            stop.wait(max(0.0, next_at - time.monotonic()))
