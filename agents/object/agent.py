"""The object agent: one scan in, poses and context events out.

Everything here is per object and constant-time per scan: the agent
estimates its own pose, decides its own events and publishes them; nothing
central sits in this path.

Scans come from the object's readers (a :class:`~.pool.ReaderPool`: then
:meth:`ObjectAgent.run` polls them at the deployment's ``scan_hz``) or from
whoever owns the agent, through :meth:`ObjectAgent.process`.

Sequence numbers: one counter per object, shared by poses and events, so a
consumer sees a gap as a lost message. It starts at the agent's start time in
milliseconds since the Unix epoch (not persisted): a restarted agent always
continues above where the previous run stopped as long as it published fewer
than 1,000 messages per second, and a jump tells a consumer that the agent
restarted.

Poses are published when they differ from the last published one (more than
``pose_epsilon_cm`` / ``pose_epsilon_deg``, or another set of readers), and
otherwise once every ``keepalive_s`` as a keep-alive, so a consumer sees every
move within one scan and a still object at a low rate.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Self, cast, get_args

import msgspec
import zenoh

from roomsense.agents.runtime import Agent, Bus, Request, put_message, reply_json
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment, ObjectAgentConfig, ObjectConfig
from roomsense.protocol.messages import Pose, ReaderDown, ReaderUp, Scan

from .detector import EventDetector, turn_between
from .errors import ObjectAgentError, StateQueryRefused
from .pool import ReaderChange, ReaderPool
from .ring import StateRing

log = logging.getLogger(__name__)

Estimator = Callable[[Scan], Pose | None]
Reporter = Callable[[Any], None]

SCAN_BUDGET = 0.8
"""Share of the scan period a cycle waits for its readers; the rest is for estimating and publishing."""


def seq_base_now() -> int:
    """The first sequence number of an agent started now: Unix time in milliseconds."""
    return int(time.time() * 1000)


class ObjectAgent(Agent):
    """Publishes one object's poses and events and serves its state queryable.

    ``readers`` (opened, or ``None`` when the owner calls :meth:`process`) and
    ``reporter`` (if it has a ``close()``) belong to the agent from then on: it
    closes them at its end.
    """

    kind: ClassVar[str] = "object"
    exclusive: ClassVar[bool] = True  # an object id is live once

    def __init__(
        self,
        deployment: Deployment,
        obj: ObjectConfig,
        estimator: Estimator,
        *,
        settings: ObjectAgentConfig | None = None,
        readers: ReaderPool | None = None,
        keepalive_s: float = 1.0,
        pose_epsilon_cm: float = 0.5,
        pose_epsilon_deg: float = 0.5,
        fmt: str = "json",
        reporter: Reporter | None = None,
        seq_base: int | None = None,
        liveliness: bool = True,
        queryable: bool = True,
    ) -> None:
        super().__init__(deployment, obj.id)
        settings = deployment.agent if settings is None else settings
        if readers is not None and settings.scan_hz <= 0:
            raise ObjectAgentError(f"agent.scan_hz must be > 0, got {settings.scan_hz}")
        if fmt not in get_args(codec.Format):
            raise ObjectAgentError(f"payload format {fmt!r} is not one of {', '.join(get_args(codec.Format))}")
        self.object_id = obj.id
        self.obj = obj
        self.settings = settings
        self.estimator = estimator
        self.readers = readers
        self.keepalive_s = keepalive_s
        self.pose_epsilon_cm = pose_epsilon_cm
        self.pose_epsilon_deg = pose_epsilon_deg
        self.fmt = cast(codec.Format, fmt)
        self.liveliness = liveliness
        self.queryable = queryable
        self.detector = EventDetector(
            moved_cm=settings.moved_cm,
            moved_deg=settings.moved_deg,
            placed_after_s=settings.placed_after_s,
            lifted_after_scans=settings.lifted_after_scans,
        )
        self.ring = StateRing(obj.ring_size or settings.ring_size)
        self._seq = seq_base_now() if seq_base is None else seq_base
        self._scan_seq = 0
        self._last_published: Pose | None = None
        self._last_published_at = 0.0
        self.published_poses = 0
        self.published_events = 0
        self.estimator_errors = 0
        self.bad_queries = 0
        self.report_errors = 0
        self.reporter = reporter
        self._state_key = self.keys.object_state(obj.id)
        self._pose_publisher: zenoh.Publisher | None = None
        self._event_publisher: zenoh.Publisher | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------ the agent's hooks

    def start(self, session: zenoh.Session, *, token: bool | None = None, stop: threading.Event | None = None) -> Self:
        """Declare on ``session``; the liveliness token unless the agent was made with ``liveliness=False``."""
        return super().start(session, token=self.liveliness if token is None else token, stop=stop)

    def declare(self, bus: Bus) -> None:
        block = zenoh.CongestionControl.BLOCK
        self._pose_publisher = bus.publisher(
            self.keys.object_pose(self.object_id), congestion_control=block, express=True
        )
        self._event_publisher = bus.publisher(
            self.keys.object_events(self.object_id), congestion_control=block, express=True
        )
        if self.queryable:
            # A ring snapshot is cheap and every object has a queryable: answered on Zenoh's thread, no worker each.
            bus.serve(self._state_key, self._answer_state, inline=True)

    def run(self, stop: threading.Event) -> None:
        """With readers: scan them at ``scan_hz`` until ``stop``; without, wait (scans come from :meth:`process`)."""
        if self.readers is None:
            stop.wait()
            return
        period = 1.0 / self.settings.scan_hz
        next_at = time.monotonic()
        while not stop.is_set():
            self.scan_once(self.readers, period * SCAN_BUDGET)
            next_at += period
            delay = next_at - time.monotonic()
            if delay < -period:
                next_at = time.monotonic()
            elif delay > 0 and stop.wait(delay):
                return

    def stop(self) -> None:
        if self.readers is not None:
            self.readers.close()
        close = getattr(self.reporter, "close", None)
        if callable(close):
            close()

    def describe(self) -> str:
        text = f"object agent {self.object_id} on {self.keys.prefix}"
        if self.readers is not None:
            text += f", readers {self.readers.describe()}"
        return text

    # ------------------------------------------------------------ sequence and publishing

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    @property
    def last_seq(self) -> int:
        return self._seq

    def next_scan_seq(self) -> int:
        """The next scan number (scans count separately from published messages)."""
        self._scan_seq += 1
        return self._scan_seq

    def _publisher(self, publisher: zenoh.Publisher | None) -> zenoh.Publisher:
        if publisher is None:
            raise ObjectAgentError(f"object agent {self.object_id} is not started (call start(session) first)")
        return publisher

    def _publish_event(self, cls: type, **fields: Any) -> Any:
        unix, hlc, timestamp = self.bus.stamp()
        event = cls(object=self.object_id, seq=self._next_seq(), time=unix, hlc=hlc, **fields)
        put_message(self._publisher(self._event_publisher), "", event, fmt=self.fmt, timestamp=timestamp)
        self.ring.append(event)
        self.published_events += 1
        if self.reporter is not None:
            try:
                self.reporter(event)
            except Exception as exc:
                self.report_errors += 1
                log.warning("%s: cannot report event %d: %s", self.object_id, event.seq, exc)
        return event

    def _pose_changed(self, pose: Pose, now: float) -> bool:
        last = self._last_published
        if last is None or now - self._last_published_at >= self.keepalive_s:
            return True
        if last.readers != pose.readers or (last.heading is None) != (pose.heading is None):
            return True
        moved = math.hypot(pose.x - last.x, pose.y - last.y) > self.pose_epsilon_cm
        return moved or turn_between(last.heading, pose.heading) > self.pose_epsilon_deg

    # ------------------------------------------------------------ one cycle

    def scan_once(self, readers: ReaderPool, budget_s: float) -> list[Any]:
        """One cycle of the scan loop: read every working reader within ``budget_s``, then :meth:`process`."""
        unix, _hlc, timestamp = self.bus.stamp()
        result = readers.cycle(budget_s)
        scan = Scan(
            object=self.object_id,
            seq=self.next_scan_seq(),
            time=unix,
            reads=tuple(result.reads),
            failed=tuple(result.failed),
        )
        try:
            return self.process(scan, timestamp, changes=result.changes, readers_up=result.readers_up)
        except Exception:
            log.exception("%s: scan %d failed", self.object_id, scan.seq)
            return []

    def process(
        self,
        scan: Scan,
        timestamp: zenoh.Timestamp,
        *,
        changes: Sequence[ReaderChange] = (),
        readers_up: int = 1,
    ) -> list[Any]:
        """Handle one scan: its pose, then reader changes, then context events. Returns what was published."""
        with self._lock:
            published: list[Any] = []
            pose = self._estimate(scan)
            now = time.monotonic()
            if pose is not None:
                pose = msgspec.structs.replace(pose, object=self.object_id, seq=0, time=scan.time, hlc=str(timestamp))
                if self._pose_changed(pose, now):
                    pose = msgspec.structs.replace(pose, seq=self._next_seq())
                    put_message(self._publisher(self._pose_publisher), "", pose, fmt=self.fmt, timestamp=timestamp)
                    self.ring.append(pose)
                    self._last_published = pose
                    self._last_published_at = now
                    self.published_poses += 1
                    published.append(pose)
            # The pose carries the scan's stamp, events are stamped as they are made: seq and HLC agree.
            for change in changes:
                if change.up:
                    published.append(self._publish_event(ReaderUp, reader=change.reader))
                else:
                    published.append(self._publish_event(ReaderDown, reader=change.reader, reason=change.reason))
            found_events = self.detector.observe(
                scan.time, pose, any_read=bool(scan.reads), any_reader_up=readers_up > 0
            )
            for found in found_events:
                published.append(self._publish_event(found.kind, **found.fields))
            return published

    def _estimate(self, scan: Scan) -> Pose | None:
        if not scan.reads:
            return None
        try:
            return self.estimator(scan)
        except Exception as exc:
            self.estimator_errors += 1
            if self.estimator_errors == 1 or self.estimator_errors % 100 == 0:
                log.warning(
                    "%s: estimator failed on scan %d (%d so far): %s",
                    self.object_id,
                    scan.seq,
                    self.estimator_errors,
                    exc,
                )
            return None

    # ------------------------------------------------------------ state queryable

    def state(self, params: dict[str, str]) -> dict[str, Any]:
        """The state reply for the selector parameters ``since`` (a seq) and ``kind`` (events | all).

        Besides the ring's messages it says the ring's size, what it holds (oldest and newest seq
        and time), its horizon at the current rate (``horizon_s``) and ``seq_base``: this run's
        messages are numbered from ``seq_base + 1``.
        """
        since_text = params.get("since")
        since: int | None = None
        if since_text is not None:
            try:
                since = int(since_text)
            except ValueError:
                raise StateQueryRefused(f"parameter since={since_text!r} is not an integer sequence number") from None
        kind = params.get("kind", "all" if since is not None else "events")
        if kind not in ("events", "all"):
            raise StateQueryRefused(f"parameter kind={kind!r} must be 'events' or 'all'")
        snapshot = self.ring.snapshot(since, events_only=kind == "events")
        # Where this run's numbering began: a consumer tells the restart's jump from lost messages by it.
        first = self.ring.first_seq
        seq_base = self.last_seq if first is None else first - 1
        return {"object": self.object_id, **snapshot, "seq_base": seq_base}

    def _answer_state(self, request: Request) -> None:
        # Replies name the object's own key, also to ``objects/*/state``: the asker learns whose state it is.
        try:
            body = self.state(request.params)
        except StateQueryRefused as exc:
            self.bad_queries += 1
            log.warning("%s: bad state query %s: %s", self.object_id, request.query.selector, exc)
            raise
        reply_json(request.query, self._state_key, body)
