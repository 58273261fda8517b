"""Terminal agents: a reader-carrying terminal over a tag grid that gets located.

In ``server`` mode (network-based) the terminal publishes each TagList on
``<prefix>/location/<terminal>/taglist`` and listens for its LocationEstimate; in ``user`` mode
(the paper's user-based alternative) it holds the tag repository itself, estimates its own
position and publishes the LocationEstimate and its Pose. Its reader is a device of the
registry (kind ``terminal``): ``sim://`` walks the grid (:class:`~.devices.SimulatedTerminal`),
any reader spec reads real tags.
"""

from __future__ import annotations

import logging
import threading
import time

from roomsense.agents.runtime import Agent, Bus, Item
from roomsense.agents.runtime.devices import DeviceContext, DeviceScope, open_device
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import ProtocolError
from roomsense.protocol.location.config import TerminalConfig
from roomsense.protocol.location.estimator import LocationEstimator
from roomsense.protocol.messages import DetectedTag, LocationEstimate, TagList

from .devices import TerminalReader
from .errors import LocationAgentError
from .publish import publish_estimate
from .repository import load_estimator

log = logging.getLogger(__name__)

SIMULATED = "sim://"
WINDOW_SHARE = 0.8
"""A reader's scan window is this share of the scan period (the rest is left for publishing)."""


class TerminalAgent(Agent):
    """One terminal (agent id = its id): scans at ``scan_hz``, then publishes its TagList or its own estimate.

    ``spec`` replaces the terminal's reader spec (``sim://`` to simulate whatever it says).
    """

    kind = "terminal"
    exclusive = True  # a terminal id is live once

    def __init__(
        self,
        deployment: Deployment,
        terminal: TerminalConfig,
        *,
        mode: str | None = None,
        spec: str | None = None,
        fmt: codec.Format = "json",
    ) -> None:
        super().__init__(deployment, terminal.id)
        self.terminal = terminal
        self.mode = mode or terminal.mode
        if self.mode not in ("server", "user"):
            raise LocationAgentError(f"terminal {terminal.id!r}: mode {self.mode!r} is not 'server' or 'user'")
        self.spec = spec or terminal.spec
        self.estimator: LocationEstimator | None = load_estimator(deployment) if self.mode == "user" else None
        self.fmt = fmt
        self.period_s = 1.0 / terminal.sim.scan_hz
        self.scope = DeviceScope()
        self.device: TerminalReader | None = None
        self.seq = 0
        self.last_estimate: LocationEstimate | None = None
        self.estimates = 0
        self.failures = 0
        self._estimate_ready = threading.Condition()

    # ---------------------------------------------------------------- the agent's hooks

    def declare(self, bus: Bus) -> None:
        context = DeviceContext(
            name=self.terminal.id, deployment=self.deployment, owner=self.terminal, scope=self.scope
        )
        # Lazy: a reader that is not plugged in yet ends its windows early until it answers.
        self.device = open_device("terminal", self.spec, context, lazy=True)
        if self.mode == "server":
            worker = bus.worker(self._on_estimate, name=f"terminal-{self.terminal.id}")
            bus.subscribe(self.keys.location(self.terminal.id, "estimate"), worker.on_sample)

    def run(self, stop: threading.Event) -> None:
        """Scan at ``scan_hz`` until ``stop`` is set."""
        period = self.period_s
        next_at = time.monotonic()
        while not stop.is_set():
            try:
                self.scan_once(period)
            except Exception:
                self.failures += 1
                log.exception("terminal %s: scan %d failed; going on", self.terminal.id, self.seq)
            next_at = max(next_at + period, time.monotonic() - period)
            stop.wait(max(0.0, next_at - time.monotonic()))

    def stop(self) -> None:
        if self.device is not None:
            self.device.close()
            self.device = None
        self.scope.close()

    def describe(self) -> str:
        terminal = self.terminal
        return (
            f"terminal {terminal.id} ({self.mode}-based, {terminal.algorithm}) at {terminal.sim.scan_hz:g} Hz "
            f"on {self.keys.location(terminal.id, '*')}, reading {self.spec}"
        )

    # ---------------------------------------------------------------- scanning

    def scan_once(self, dt: float | None = None) -> TagList:
        """Read one window ``dt`` seconds (default: one period) after the last, publish; returns the TagList read."""
        if self.device is None:
            raise LocationAgentError(f"terminal {self.terminal.id} is not started (call start(session) first)")
        read = self.device.scan_tags(WINDOW_SHARE * self.period_s, self.period_s if dt is None else dt)
        self.seq += 1
        now, hlc, timestamp = self.bus.stamp()
        tags = tuple(DetectedTag(tag=uid, rss=rss) for uid, rss in read.items())
        taglist = TagList(terminal=self.terminal.id, seq=self.seq, time=now, tags=tags, hlc=hlc)
        if self.estimator is None:  # server mode: the location server estimates
            key = self.keys.location(self.terminal.id, "taglist")
            self.bus.put(key, taglist, fmt=self.fmt, timestamp=timestamp)
            return taglist
        try:
            estimate = self.estimator.estimate(taglist, self.terminal.algorithm)
        except ProtocolError as exc:
            self.failures += 1
            log.info("terminal %s: no fix at seq %d: %s", self.terminal.id, self.seq, exc)
            return taglist
        self._got(publish_estimate(self.bus, estimate, room=self.deployment.room, fmt=self.fmt))
        return taglist

    # ---------------------------------------------------------------- estimates

    def _on_estimate(self, item: Item) -> None:
        self._got(codec.decode(item.payload, LocationEstimate, codec.format_of(item.encoding)))

    def _got(self, estimate: LocationEstimate) -> None:
        with self._estimate_ready:
            self.last_estimate = estimate
            self.estimates += 1
            self._estimate_ready.notify_all()

    def wait_for_estimates(self, count: int, timeout: float = 5.0) -> bool:
        """Block until ``count`` estimates arrived (server mode) or were made (user mode) in total; False on timeout."""
        with self._estimate_ready:
            return self._estimate_ready.wait_for(lambda: self.estimates >= count, timeout)
