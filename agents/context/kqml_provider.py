"""The Zenoh-backed :class:`~roomsense.kqml.provider.ContextProvider`: KQML questions answered from the live state.

Predicates (lengths cm, angles degrees, times Unix seconds)::

    (pose ?obj ?x ?y ?heading)        from the context state; ?heading is nil when unknown
    (in-zone ?obj ?zone)              zone membership (with the state's hysteresis)
    (near ?a ?b ?cm)                  unbound ?cm: the proximity relation; a bound number: pairs within it
    (facing ?obj ?target)             facing relations (targets are objects or zones)
    (on-tile ?player ?tile)           occupied floor tiles
    (location ?terminal ?x ?y)        terminals' latest location estimates
    (lost ?obj)                       objects whose agent's liveliness token went away
    (trajectory ?obj t1 t2 ?points)   history over Zenoh: ((t x y heading) …) between t1 and t2
    (where-at ?obj t ?x ?y)           history over Zenoh: where the object was at t

Tell: ``(pose obj x y heading [sigma_cm])`` is published as a :class:`Pose` on
``objects/<obj>/pose`` with estimator ``kqml`` (and so reaches the context
state, the history store and every other subscriber like any pose);
``(lifted obj)`` publishes an ``ObjectLifted`` event. Untell of a pose means
the object no longer stands there: an ``ObjectLifted`` event with that pose.
Derived predicates cannot be told.

Only the object's reporter speaks for it: a tell about ``obj`` is taken from the
KQML agent the deployment names as ``kqml_reporter`` of ``obj`` in ``[[objects]]``,
on the connection that registered that name, and only while ``obj`` has no live
agent of its own; anything else is refused with an ``error`` that says why (and
counted in ``context/stats`` like any refused sample). While the reporter's
connection stays registered, the context agent holds ``obj``'s liveliness token
``agents/object/<obj>`` on its behalf (declared at its first accepted tell,
undeclared when the connection goes or unregisters), so the context, the
history store and everyone else see a told object like any other. A told pose
is validated like any sample (heading taken modulo 360) and gets the object's
next sequence number: one above the last the context knows of it, or the time in
milliseconds at the first tell of this run, like an object agent's start.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np
import zenoh

from roomsense.agents.runtime.watchers import Watchers
from roomsense.kqml.errors import FactRejected, ProviderError, UnknownPredicate
from roomsense.kqml.provider import Teller, Unwatch, WatchCallback
from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.keys import check_chunk
from roomsense.protocol.messages import ObjectLifted, Pose
from roomsense.protocol.validation import SampleRefused, reasons, stamp_of

if TYPE_CHECKING:
    from .agent import ContextAgent

log = logging.getLogger(__name__)

PREDICATES = ("pose", "in-zone", "near", "facing", "on-tile", "location", "lost", "trajectory", "where-at")
_AFFECTS = {
    "pose": ("pose",),
    "lifted": ("pose",),
    "in-zone": ("in-zone",),
    "near": ("near",),
    "facing": ("facing",),
    "on-tile": ("on-tile",),
    "location": ("location",),
    "alive": ("lost",),
}
"""State change names → the predicates whose answers they may change (a bound ``near`` also moves with poses)."""


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FactRejected(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _matches(fact: tuple[Any, ...], args: tuple[Any, ...]) -> bool:
    return all(bound is None or bound == value for bound, value in zip(args, fact, strict=True))


@dataclass
class _Told:
    """An object the context speaks for on its reporter's behalf: its token and the reporter's connection."""

    reporter: str
    token: zenoh.LivelinessToken
    holds: Callable[[], bool]


class ZenohContextProvider:
    """Answers from a :class:`ContextAgent`'s state; history questions go to ``<prefix>/history/**`` over Zenoh."""

    def __init__(self, agent: ContextAgent, *, history_timeout_s: float = 3.0, coalesce_s: float = 0.02) -> None:
        self.agent = agent
        self.bus = agent.bus
        self.session: zenoh.Session = agent.session
        self.keys = agent.keys
        self.history_timeout_s = history_timeout_s
        self.coalesce_s = coalesce_s
        self._seqs: dict[str, int] = {}
        self._seq_lock = threading.Lock()
        self._watchers = Watchers()
        self._pending: set[str] = set()
        self._pending_lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._unwatch_agent: Callable[[], None] | None = None
        self._told: dict[str, _Told] = {}
        self._told_lock = threading.Lock()
        self.told = 0
        self.refused = 0

    # ---------------------------------------------------------------- asking

    def predicates(self) -> Collection[str]:
        return PREDICATES

    async def facts(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        if predicate in ("trajectory", "where-at"):
            return await self._history(predicate, args)
        arity = {"pose": 4, "in-zone": 2, "near": 3, "facing": 2, "on-tile": 2, "location": 3, "lost": 1}
        if predicate not in arity:
            raise UnknownPredicate(predicate, PREDICATES)
        if len(args) != arity[predicate]:
            raise ProviderError(f"({predicate} …) takes {arity[predicate]} arguments, got {len(args)}")
        with self.agent.lock:
            facts = self._live(predicate, args)
        return [fact for fact in facts if _matches(fact, args)] if predicate != "near" else facts

    def _live(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        state = self.agent.state
        first = args[0] if isinstance(args[0], str) else None
        ids = [first] if first is not None and first in state else ([] if first is not None else state.object_ids())
        facts: list[tuple[Any, ...]] = []
        if predicate == "pose":
            for object_id in ids:
                pose = state.tracked(object_id).pose
                if pose is not None and state.tracked(object_id).kind == "object":
                    facts.append((object_id, pose.x, pose.y, pose.heading))
            return facts
        if predicate == "location":
            for object_id in ids:
                tracked = state.tracked(object_id)
                if tracked.pose is not None and tracked.kind == "terminal":
                    facts.append((object_id, tracked.pose.x, tracked.pose.y))
            return facts
        if predicate == "in-zone":
            return [(o, zone) for o in ids for zone in sorted(state.tracked(o).zones)]
        if predicate == "facing":
            return [(o, target) for o in ids for _, target in sorted(state.tracked(o).facing)]
        if predicate == "lost":
            return [(o,) for o in ids if state.tracked(o).token is False]
        if predicate == "on-tile":
            return [(player, tile) for (_, tile), (player, _) in sorted(state.tiles.items())]
        return self._near(args)

    def _near(self, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        state = self.agent.state
        a, b, within = args
        if within is None:
            pairs = [(x, y, d) for x, y, d in state.near_pairs()] + [(y, x, d) for x, y, d in state.near_pairs()]
            return [p for p in pairs if (a is None or p[0] == a) and (b is None or p[1] == b)]
        limit = _number(within, "the distance of (near a b cm)")
        posed = [(o, state.tracked(o).pose) for o in state.object_ids() if state.tracked(o).pose is not None]
        if len(posed) < 2:
            return []
        names = [o for o, _ in posed]
        xy = np.array([(p.x, p.y) for _, p in posed])  # type: ignore[union-attr]
        dist = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        facts = []
        for i, j in zip(*np.nonzero(dist <= limit), strict=True):
            if i != j and (a is None or names[i] == a) and (b is None or names[j] == b):
                facts.append((names[i], names[j], within))
        return facts

    async def _history(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        if predicate == "trajectory":
            if len(args) != 4:
                raise ProviderError(f"(trajectory obj t1 t2 ?points) takes 4 arguments, got {len(args)}")
            obj, t1, t2, _ = args
            if not isinstance(obj, str) or t1 is None or t2 is None:
                raise ProviderError("(trajectory obj t1 t2 ?points) needs obj, t1 and t2 bound")
            start, end = _number(t1, "t1"), _number(t2, "t2")
            body = await self._get(f"objects/{self._chunk(obj)}/trajectory", f"from={start!r};to={end!r}")
            points = tuple(tuple(row[:4]) for row in body.get("rows", ()))  # [t, x, y, heading, seq, …]
            return [(obj, t1, t2, points)]
        if len(args) != 4:
            raise ProviderError(f"(where-at obj t ?x ?y) takes 4 arguments, got {len(args)}")
        obj, t, x, y = args
        if not isinstance(obj, str) or t is None:
            raise ProviderError("(where-at obj t ?x ?y) needs obj and t bound")
        body = await self._get(f"objects/{self._chunk(obj)}/at", f"t={_number(t, 't')!r}")
        pose = body.get("pose")
        if not pose:
            return []
        fact = (obj, t, pose["x"], pose["y"])
        return [fact] if _matches(fact, (obj, t, x, y)) else []

    @staticmethod
    def _chunk(object_id: str) -> str:
        try:
            return check_chunk(object_id, "object id")
        except KeyExprError as exc:
            raise ProviderError(str(exc)) from None

    async def _get(self, path: str, params: str) -> dict[str, Any]:
        selector = f"{self.keys.history(path)}?{params}"
        return await asyncio.to_thread(self._get_blocking, selector)

    def _get_blocking(self, selector: str) -> dict[str, Any]:
        errors: list[str] = []
        for reply in self.session.get(selector, timeout=self.history_timeout_s):
            if reply.ok is not None:
                return msgspec.json.decode(reply.ok.payload.to_bytes())
            if reply.err is not None:
                errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
        if errors:
            raise ProviderError(f"history store refused {selector}: {errors[0]}")
        raise ProviderError(f"no history store answered {selector} within {self.history_timeout_s} s")

    # ---------------------------------------------------------------- telling

    def _next_seq(self, object_id: str) -> int:
        """One above the last seq of ``object_id`` this provider used or the context knows; else the time in ms.

        Only :meth:`_used` takes it, once the message is valid: a refused tell leaves no hole in the numbers.
        """
        with self.agent.lock:
            known = self.agent.state.tracked(object_id).pose if object_id in self.agent.state else None
        with self._seq_lock:
            last = self._seqs.get(object_id)
            if last is None:
                last = max(int(time.time() * 1000) - 1, known.seq if known is not None else -1)
            elif known is not None:
                last = max(last, known.seq)
            return last + 1

    def _used(self, object_id: str, seq: int) -> None:
        with self._seq_lock:
            self._seqs[object_id] = max(seq, self._seqs.get(object_id, seq))

    def _object_of(self, fact: tuple[Any, ...]) -> str:
        obj = fact[1] if len(fact) > 1 else None
        if not isinstance(obj, str):
            raise FactRejected(f"the object of a told ({fact[0]} …) must be a symbol, got {obj!r}")
        return self._chunk(obj)

    def _refuse(self, object_id: str, reason: str, message: str) -> FactRejected:
        self.refused += 1
        self.agent.garbage.count(self.keys.object_pose(object_id), reason, message)
        return FactRejected(message)

    def _authorise(self, object_id: str, teller: Teller) -> None:
        """Only ``object_id``'s reporter, on its own registered connection, while no agent of its own lives."""
        configured = next((o for o in self.agent.deployment.objects if o.id == object_id), None)
        reporter = "" if configured is None else configured.kqml_reporter
        if configured is None:
            raise self._refuse(
                object_id,
                reasons.NOT_REPORTER,
                f"{object_id} is not in the deployment's [[objects]]: only a listed object with a kqml_reporter"
                " can be told about over KQML",
            )
        if not reporter:
            raise self._refuse(
                object_id,
                reasons.NOT_REPORTER,
                f"{object_id} names no KQML reporter (kqml_reporter of {object_id} in [[objects]]): only its own"
                " agent speaks for it",
            )
        if teller.name.lower() != reporter.lower() or not teller.registered or not teller.holds():
            raise self._refuse(
                object_id,
                reasons.NOT_REPORTER,
                f"only the KQML agent registered as {reporter} may tell about {object_id}; this is"
                f" {teller.name or 'an unnamed connection'}{'' if teller.registered else ', not registered'}",
            )
        with self._told_lock:
            ours = object_id in self._told
        admission = self.agent.admission
        if not ours and admission is not None:
            with self.agent.lock:
                alive = admission.sources.alive(object_id)
            if alive:
                raise self._refuse(
                    object_id,
                    reasons.HAS_AGENT,
                    f"{object_id} has a live agent of its own (its token agents/object/{object_id} lives): that"
                    " agent speaks for it, KQML tells about it are refused",
                )

    def _speak_for(self, object_id: str, teller: Teller) -> None:
        """Hold ``object_id``'s liveliness token for its reporter (once, until the reporter's connection goes)."""
        with self._told_lock:
            if object_id in self._told:
                return
            token = self.session.liveliness().declare_token(self.keys.agent("object", object_id))
            self._told[object_id] = _Told(teller.name, token, teller.holds)
        log.info("KQML agent %s reports %s: the context holds its token on its behalf", teller.name, object_id)

    def check_reporters(self) -> None:
        """Undeclare the tokens of told objects whose reporter's connection went or unregistered."""
        with self._told_lock:
            gone = [(o, told) for o, told in self._told.items() if not told.holds()]
            for object_id, _ in gone:
                del self._told[object_id]
        for object_id, told in gone:
            told.token.undeclare()
            log.info("KQML agent %s is gone: %s's token is undeclared", told.reporter, object_id)

    def _pose_of(self, fact: tuple[Any, ...], teller: Teller) -> tuple[Pose, zenoh.Timestamp]:
        if len(fact) not in (5, 6):
            raise FactRejected(f"a told pose is (pose obj x y heading [sigma_cm]), got {len(fact) - 1} arguments")
        _, obj, x, y, heading, *sigma = fact
        object_id = self._object_of(fact)
        heading_value = None if heading in (None, "nil", "NIL") else _number(heading, "heading") % 360.0
        sigma_xy = _number(sigma[0], "sigma_cm") if sigma else 0.0
        x_value, y_value = _number(x, "x"), _number(y, "y")
        self._authorise(object_id, teller)
        now, hlc, timestamp = self.bus.stamp()
        pose = Pose(
            object=obj,
            seq=self._next_seq(object_id),
            time=now,
            x=x_value,
            y=y_value,
            heading=heading_value,
            sigma_xy=sigma_xy,
            sigma_heading=None,
            readers=(),
            estimator="kqml",
            hlc=hlc,
            quality=(f"told-by:{teller.name}",) if teller.name else (),
        )
        self._validate(object_id, pose, hlc)
        return pose, timestamp

    def _validate(self, object_id: str, message: Any, hlc: str) -> None:
        admission = self.agent.admission
        if admission is None:
            return
        stamp = stamp_of(hlc)
        try:
            checked = admission.validator.recheck(message)
            with self.agent.lock:
                if isinstance(checked, Pose):
                    admission.validator.check_pose(checked, time.time(), None if stamp is None else stamp[0])
                else:
                    admission.validator.check_event(checked, time.time(), None if stamp is None else stamp[0])
        except SampleRefused as refused:
            raise self._refuse(
                object_id,
                refused.reason,
                f"a told {message.__struct_config__.tag} of {object_id} is refused: {refused}",
            ) from None

    async def tell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        """A tell from a bridge that does not say who tells: taken as from an unregistered ``sender``."""
        await self.tell_by(fact, teller=Teller(sender))

    async def untell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        await self.untell_by(fact, teller=Teller(sender))

    async def tell_by(self, fact: tuple[Any, ...], *, teller: Teller) -> None:
        predicate = fact[0] if fact else None
        if predicate == "pose":
            pose, timestamp = self._pose_of(fact, teller)
            self._used(pose.object, pose.seq)
            self._speak_for(pose.object, teller)
            self.bus.put(self.keys.object_pose(pose.object), pose, timestamp=timestamp)
        elif predicate == "lifted" and len(fact) == 2 and isinstance(fact[1], str):
            self._lift(self._object_of(fact), teller)
        elif predicate in PREDICATES:
            raise FactRejected(f"({predicate} …) is derived from poses; tell (pose obj x y heading) instead")
        else:
            raise UnknownPredicate(str(predicate), ("pose", "lifted"))
        self.told += 1

    async def untell_by(self, fact: tuple[Any, ...], *, teller: Teller) -> None:
        if not fact or fact[0] != "pose" or len(fact) < 2 or not isinstance(fact[1], str):
            raise FactRejected("only (pose obj …) can be untold")
        self._lift(self._object_of(fact), teller)

    def _lift(self, object_id: str, teller: Teller) -> None:
        self._authorise(object_id, teller)
        last: Pose | None = None
        with self.agent.lock:
            if object_id in self.agent.state:
                last = self.agent.state.tracked(object_id).pose
        now, hlc, timestamp = self.bus.stamp()
        event = ObjectLifted(object=object_id, seq=self._next_seq(object_id), time=now, last=last, hlc=hlc)
        self._validate(object_id, event, hlc)
        self._used(object_id, event.seq)
        self._speak_for(object_id, teller)
        self.bus.put(self.keys.object_events(object_id), event, timestamp=timestamp)

    # ---------------------------------------------------------------- watching

    def watch(self, callback: WatchCallback) -> Unwatch:
        unwatch = self._watchers.add(callback)
        with self._pending_lock:
            if self._unwatch_agent is None:
                self._unwatch_agent = self.agent.watch(self._changed)
        return unwatch

    def _changed(self, names: frozenset[str]) -> None:
        predicates = {p for name in names for p in _AFFECTS.get(name, ())}
        if "pose" in predicates:
            predicates.add("near")
        if not predicates:
            return
        with self._pending_lock:
            self._pending |= predicates
            if self._timer is None:
                self._timer = threading.Timer(self.coalesce_s, self._fire)
                self._timer.daemon = True
                self._timer.start()

    def _fire(self) -> None:
        with self._pending_lock:
            changed, self._pending = frozenset(self._pending), set()
            self._timer = None
        self._watchers.notify(changed)

    def close(self) -> None:
        """Stop watching the agent and undeclare the tokens held for reporters."""
        with self._pending_lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            unwatch, self._unwatch_agent = self._unwatch_agent, None
        if unwatch is not None:
            unwatch()
        with self._told_lock:
            told, self._told = self._told, {}
        for entry in told.values():
            try:
                entry.token.undeclare()
            except Exception as exc:  # gone with its session
                log.debug("undeclaring a reporter's token: %s", exc)
