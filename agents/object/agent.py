"""The object agent's core: one scan in, poses and context events out.

Everything here is per object and constant-time per scan: the agent
estimates its own pose, decides its own events and publishes them; nothing
central sits in this path.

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
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from roomsense.agents.errors import AgentError
from roomsense.agents.session import declare_token, parse_selector_params, put_message, reply_error, reply_json, stamp
from roomsense.protocol.deployment import ObjectAgentConfig, ObjectConfig
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import Pose, ReaderDown, ReaderUp, Scan

from .detector import EventDetector, turn_between
from .pool import ReaderChange
from .ring import StateRing

log = logging.getLogger(__name__)

Estimator = Callable[[Scan], Pose | None]
Reporter = Callable[[Any], None]


class ObjectAgentError(AgentError):
    """The object agent cannot run (bad reader spec, estimator, configuration)."""


def seq_base_now() -> int:
    """The first sequence number of an agent started now: Unix time in milliseconds."""
    return int(time.time() * 1000)


class ObjectAgent:
    """Publishes one object's poses and events and serves its state queryable."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        obj: ObjectConfig,
        settings: ObjectAgentConfig,
        estimator: Estimator,
        *,
        keepalive_s: float = 1.0,
        pose_epsilon_cm: float = 0.5,
        pose_epsilon_deg: float = 0.5,
        fmt: str = "json",
        reporter: Reporter | None = None,
        seq_base: int | None = None,
        liveliness: bool = True,
        queryable: bool = True,
    ) -> None:
        self.session = session
        self.keys = keys
        self.object_id = obj.id
        self.obj = obj
        self.settings = settings
        self.estimator = estimator
        self.keepalive_s = keepalive_s
        self.pose_epsilon_cm = pose_epsilon_cm
        self.pose_epsilon_deg = pose_epsilon_deg
        self.fmt = fmt
        self.detector = EventDetector(
            moved_cm=settings.moved_cm,
            moved_deg=settings.moved_deg,
            placed_after_s=settings.placed_after_s,
            lifted_after_scans=settings.lifted_after_scans,
        )
        self.ring = StateRing(settings.ring_size)
        self._seq = seq_base_now() if seq_base is None else seq_base
        self._scan_seq = 0
        self._last_published: Pose | None = None
        self._last_published_at = 0.0
        self.published_poses = 0
        self.published_events = 0
        self.estimator_errors = 0
        self.bad_queries = 0
        self._lock = threading.Lock()
        self._pose_publisher = session.declare_publisher(
            keys.object_pose(obj.id), congestion_control=zenoh.CongestionControl.BLOCK, express=True
        )
        self._event_publisher = session.declare_publisher(
            keys.object_events(obj.id), congestion_control=zenoh.CongestionControl.BLOCK, express=True
        )
        self._state_key = keys.object_state(obj.id)
        self._queryable = session.declare_queryable(self._state_key, self._on_query) if queryable else None
        self._token = declare_token(session, keys.agent("object", obj.id)) if liveliness else None
        self._reporter = reporter
        self.report_errors = 0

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

    def _publish_event(self, cls: type, **fields: Any) -> Any:
        unix, hlc, timestamp = stamp(self.session)
        event = cls(object=self.object_id, seq=self._next_seq(), time=unix, hlc=hlc, **fields)
        put_message(self._event_publisher, "", event, fmt=self.fmt, timestamp=timestamp)  # type: ignore[arg-type]
        self.ring.append(event)
        self.published_events += 1
        if self._reporter is not None:
            try:
                self._reporter(event)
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

    def process(
        self,
        scan: Scan,
        timestamp: zenoh.Timestamp,
        *,
        changes: list[ReaderChange] | tuple[ReaderChange, ...] = (),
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
                    put_message(self._pose_publisher, "", pose, fmt=self.fmt, timestamp=timestamp)  # type: ignore[arg-type]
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
        """The state reply for the selector parameters ``since`` (a seq) and ``kind`` (events | all)."""
        since_text = params.get("since")
        since: int | None = None
        if since_text is not None:
            try:
                since = int(since_text)
            except ValueError:
                raise ObjectAgentError(f"parameter since={since_text!r} is not an integer sequence number") from None
        kind = params.get("kind", "all" if since is not None else "events")
        if kind not in ("events", "all"):
            raise ObjectAgentError(f"parameter kind={kind!r} must be 'events' or 'all'")
        snapshot = self.ring.snapshot(since, events_only=kind == "events")
        return {"object": self.object_id, **snapshot}

    def _on_query(self, query: zenoh.Query) -> None:
        # ``with`` finalizes the query on exit, whatever else still refers to it.
        with query:
            selector = str(query.selector)
            try:
                body = self.state(parse_selector_params(query))
            except ObjectAgentError as exc:
                self.bad_queries += 1
                log.warning("%s: bad state query %s: %s", self.object_id, selector, exc)
                reply_error(query, str(exc))
                return
            reply_json(query, self._state_key, body)

    # ------------------------------------------------------------ lifetime

    def close(self) -> None:
        for entity in (self._token, self._queryable, self._pose_publisher, self._event_publisher):
            if entity is None:
                continue
            try:
                entity.undeclare()
            except Exception as exc:
                log.debug("%s: undeclare: %s", self.object_id, exc)

    def __enter__(self) -> ObjectAgent:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
