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

Rooms: in a building, a pose on a carpet of another room (:attr:`Pose.room`) hands the object
over (:mod:`.handover`): the agent says ``ObjectLeaving`` in the room it leaves, waits (briefly)
for that room's context to let it go, moves its publishers, state queryable and liveliness token
under the new room's prefix, says ``ObjectEntering`` there and publishes the pose. Its sequence
numbers run on; its ring keeps what it published in both rooms.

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
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ObjectEntering, ObjectLeaving, Pose, ReaderDown, ReaderUp, Scan

from .detector import EventDetector, turn_between
from .errors import ObjectAgentError, StateQueryRefused
from .handover import await_release, holders_of
from .pool import ReaderChange, ReaderPool
from .ring import StateRing
from .twins import TwinWatch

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
        handover_wait_s: float = 1.0,
        twin_check_s: float | None = 5.0,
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
        self.handover_wait_s = handover_wait_s
        """How long a handover waits for the left room's context to let the object go."""
        self.room = deployment.room
        """The room the agent speaks in now (its keys' prefix is ``<site>/<room>``)."""
        self.handovers = 0
        self.twin_check_s = twin_check_s
        """How often :meth:`run` looks for another live agent with this id (:mod:`.twins`); ``None``: never."""
        self.twins: TwinWatch | None = None
        self._token_wanted = liveliness
        self._queryable: zenoh.Queryable | None = None
        self.detector = EventDetector(
            moved_cm=settings.moved_cm,
            moved_deg=settings.moved_deg,
            placed_after_s=settings.placed_after_s,
            lifted_after_scans=settings.lifted_after_scans,
        )
        self.ring = StateRing(obj.ring_size or settings.ring_size)
        self._seq = seq_base_now() if seq_base is None else seq_base
        self.seq_base = self._seq
        """This run's messages are numbered from ``seq_base + 1``."""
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
        self._token_wanted = self.liveliness if token is None else token
        return super().start(session, token=self._token_wanted, stop=stop)

    def declare(self, bus: Bus) -> None:
        self._declare_streams(bus)

    def _declare_streams(self, bus: Bus) -> None:
        """The room's publishers and state queryable, under the agent's current prefix."""
        block = zenoh.CongestionControl.BLOCK
        self._pose_publisher = bus.publisher(
            self.keys.object_pose(self.object_id), congestion_control=block, express=True
        )
        self._event_publisher = bus.publisher(
            self.keys.object_events(self.object_id), congestion_control=block, express=True
        )
        self._state_key = self.keys.object_state(self.object_id)
        if self.queryable:
            # A ring snapshot is cheap and every object has a queryable: answered on Zenoh's thread, no worker each.
            self._queryable = bus.serve(self._state_key, self._answer_state, inline=True)

    def run(self, stop: threading.Event) -> None:
        """With readers: scan them at ``scan_hz`` until ``stop``; without, wait (scans come from :meth:`process`).

        Meanwhile another live agent with this id is looked for (:mod:`.twins`); when this one is the one
        to give way, the loop ends with an :class:`~.errors.ObjectAgentError` saying why.
        """
        if self.twin_check_s is not None and self._token_wanted and self.queryable:
            self.twins = TwinWatch(self.object_id, self.session, self._twin_probe, lambda: self.seq_base)
            name = f"twins-{self.object_id}"
            threading.Thread(target=self._watch_twins, args=(stop,), name=name, daemon=True).start()
        if self.readers is None:
            while not stop.wait(0.1):
                self._check_twins()
            return
        period = 1.0 / self.settings.scan_hz
        next_at = time.monotonic()
        while not stop.is_set():
            self._check_twins()
            self.scan_once(self.readers, period * SCAN_BUDGET)
            next_at += period
            delay = next_at - time.monotonic()
            if delay < -period:
                next_at = time.monotonic()
            elif delay > 0 and stop.wait(delay):
                return

    def _twin_probe(self) -> tuple[str, str]:
        """The room the agent speaks in, and where its twins would answer: in a building, any room of the site."""
        if any(carpet.room for carpet in self.deployment.carpets):
            return self.keys.prefix, Keys.site_wide(self.keys.prefix.split("/", 1)[0]).object_state(self.object_id)
        return self.keys.prefix, self._state_key

    def _check_twins(self) -> None:
        verdict = None if self.twins is None else self.twins.verdict
        if verdict is not None:
            raise ObjectAgentError(verdict)

    def _watch_twins(self, stop: threading.Event) -> None:
        """Look soon after the start (two agents started at once), then every ``twin_check_s``."""
        interval = self.twin_check_s or 5.0
        if stop.wait(min(0.5, interval)):
            return
        watch = self.twins
        while watch is not None:
            try:
                if watch.check() is not None:
                    return
            except Exception as exc:  # the session is closing
                log.debug("%s: twin check: %s", self.object_id, exc)
                return
            deadline = time.monotonic() + interval
            while not watch.wake.wait(0.2) and time.monotonic() < deadline and not stop.is_set():
                pass
            watch.wake.clear()
            if stop.is_set():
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
                if pose.room and pose.room != self.room:
                    timestamp, said = self._hand_over(pose.room)
                    published.extend(said)
                    unix = timestamp.get_time_as_ntp64().as_secs_f64()
                    pose = msgspec.structs.replace(pose, time=unix, hlc=str(timestamp))
                    now = time.monotonic()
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

    # ------------------------------------------------------------ rooms

    def _hand_over(self, to_room: str) -> tuple[zenoh.Timestamp, list[Any]]:
        """Leave the current room for ``to_room``; returns a fresh stamp for the first pose there and what it said.

        The order keeps every context's view of the object in one room at a time: ``ObjectLeaving`` in
        the old room, the old room's context lets the object go (waited for up to ``handover_wait_s``
        when the room has one), the old token and declarations go, the new ones come (token before
        anything is said, so the new room's context knows whose samples follow), ``ObjectEntering``.
        """
        bus = self.bus
        session = bus.session
        from_room, old = self.room, self.keys
        started = time.monotonic()
        said: list[Any] = []
        leave = lambda: said.append(self._publish_event(ObjectLeaving, to_room=to_room))  # noqa: E731
        released = await_release(session, old, self.object_id, leave, self.handover_wait_s)
        bus.undeclare_token()
        for entity in (self._queryable, self._pose_publisher, self._event_publisher):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception as exc:  # gone with its session already
                    log.debug("%s: undeclare at handover: %s", self.object_id, exc)
        new = Keys.of(old.prefix.split("/", 1)[0], to_room)
        self.keys = bus.keys = new
        self.room = to_room
        self._last_published = None
        self._declare_streams(bus)
        if self._token_wanted:
            others = holders_of(session, self.token_key)
            if others:
                log.error(
                    "%s: %s is held already by %s: a second agent with the id %r is live in room %r; this agent"
                    " speaks there too and that room's context refuses one of them (stop the other one, or give"
                    " it another id)",
                    self.object_id,
                    self.token_key,
                    ", ".join(others),
                    self.object_id,
                    to_room,
                )
            bus.declare_token(self.token_key)
        said.append(self._publish_event(ObjectEntering, from_room=from_room))
        self.handovers += 1
        log.info(
            "%s: handed over from %s to %s in %.1f ms (%s); publishing under %s",
            self.object_id,
            from_room,
            to_room,
            (time.monotonic() - started) * 1000,
            released,
            new.prefix,
        )
        return bus.stamp()[2], said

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
        return {"object": self.object_id, **snapshot, "seq_base": self.seq_base, "room": self.room}

    def _answer_state(self, request: Request) -> None:
        # Replies name the object's own key, also to ``objects/*/state``: the asker learns whose state it is.
        if self.twins is not None and "twin" in request.params:
            self.twins.heard(request.params)
        try:
            body = self.state(request.params)
        except StateQueryRefused as exc:
            self.bad_queries += 1
            log.warning("%s: bad state query %s: %s", self.object_id, request.query.selector, exc)
            raise
        reply_json(request.query, self._state_key, body)
