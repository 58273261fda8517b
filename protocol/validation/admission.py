"""Admission: everything a receiver applies to a sample before it counts, in one object per receiver.

:class:`Admission` = a :class:`~.samples.SampleValidator` (the checks) + a
:class:`~.sources.SourceRegistry` (who speaks for which object) + the samples held while their
object's token is not known yet. The context agent, the history store (live ingest and
backfill) and the KQML bridge each keep one and feed it the same way:

* ``token(kind, object_id, alive, now)`` for every change of ``agents/object/*`` and
  ``agents/terminal/*`` (and every token a liveliness ``get`` found at start);
* ``pose(...)`` / ``event(...)`` for each live sample of an object: ``True`` when it counts now,
  ``False`` when it is held; a refusal raises :class:`~.reasons.SampleRefused`;
* ``stream_event(...)`` for context and floor events (checked, not bound to a source);
* ``replayed(...)`` for messages out of an object agent's ring (a backfill, a rebuild);
* ``expire(now)`` now and then: held samples whose token did not come in ``hold_s`` are refused.

A held sample is not lost: it comes back from :meth:`Admission.token` when its object's token
appears (judged then by its source), or from :meth:`Admission.expire` as refused
(:data:`~.reasons.NO_AGENT`). A receiver may learn of a sample before the token of the agent that
published it (a receiver that has just started, or samples and tokens taken by different
threads); holding closes that race without taking samples for objects nobody speaks for.
Pure: the caller passes its clock (``now``, Unix seconds) and serialises access.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import msgspec

from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment

from . import reasons
from .reasons import SampleRefused, reason_of_decode_error
from .samples import SampleValidator, stamp_of
from .sources import SourceRegistry

HOLD_S = 3.0
"""How long a sample waits for its object's token."""
MAX_HELD = 20_000
"""Samples held at most, all objects together; beyond, a sample without a known token is refused at once."""

_ZID = re.compile(r"zid:\s*([0-9a-fA-F]+)")
_NTP_FRACTION = 2.0**-32
_UNSEEN = object()


class Held(NamedTuple):
    key: str
    object_id: str
    source: str
    seq: int
    since: float
    message: Any
    item: Any


@dataclass
class Released:
    """What a token's arrival did to the samples held for its object."""

    accepted: list[tuple[Any, Any]] = field(default_factory=list)
    """``(message, item)`` of the held samples that count now, in arrival order."""
    refused: list[tuple[str, SampleRefused]] = field(default_factory=list)
    """(key, why) of those refused now (another source speaks for the object)."""


def source_id(replier: str | None) -> str:
    """The Zenoh id of a replier: a plain id, or the text of a ``zenoh.EntityGlobalId`` (``… zid: <id>, eid: …``)."""
    if not replier:
        return ""
    found = _ZID.search(replier)
    return found.group(1) if found else replier.strip()


class Admission:
    """The checks, the sources and the held samples of one receiver."""

    def __init__(
        self,
        deployment: Deployment,
        *,
        hold_s: float = HOLD_S,
        linger_s: float = 5.0,
        rebind_after_s: float = 10.0,
        max_held: int = MAX_HELD,
    ) -> None:
        self.validator = SampleValidator(deployment)
        self.sources = SourceRegistry(linger_s=linger_s, rebind_after_s=rebind_after_s)
        self.hold_s = hold_s
        self.max_held = max_held
        self._held: dict[str, deque[Held]] = {}
        self._held_count = 0
        self._decoders: dict[tuple[Any, str], Any] = {}
        validator = self.validator
        bounds = validator.bounds
        self._limits = (
            validator.max_payload_bytes,
            validator.future_skew_s,
            validator.past_skew_s,
            bounds.x_min,
            bounds.x_max,
            bounds.y_min,
            bounds.y_max,
        )
        """What :meth:`live_pose` checks, in one tuple: read once per sample."""
        self._hot: tuple[Any, str, Any] = (None, "", None)
        """The decoder :meth:`live_pose` used last, with its kind and format."""
        self._verdicts = validator.verdicts
        self._entries = self.sources.entries

    # ---------------------------------------------------------------- tokens

    def token(self, kind: str, object_id: str, alive: bool, now: float) -> Released:
        """A liveliness token changed; when it appeared, the samples held for its object are judged."""
        self.sources.token(kind, object_id, alive, now)
        released = Released()
        if not alive:
            return released
        held = self._held.pop(object_id, None)
        if not held:
            return released
        self._held_count -= len(held)
        check = self.sources.check
        for entry in held:
            try:
                check(object_id, entry.source, entry.seq, now)
            except SampleRefused as refused:
                released.refused.append((entry.key, refused))
            else:
                released.accepted.append((entry.message, entry.item))
        return released

    # ---------------------------------------------------------------- live samples

    def pose(self, object_id: str, pose: Any, hlc: str, now: float, *, key: str = "", item: Any = None) -> bool:
        """A live pose of ``object_id`` (decoded, named by its key) whose sample carried ``hlc``.

        True: it counts now. False: it is held until its object's token is known (``(pose, item)``
        comes back from :meth:`token`). Raises :class:`~.reasons.SampleRefused`.
        """
        self.validator.check_object(object_id)
        stamp, source = self._stamp(hlc)
        self.validator.check_pose(pose, now, stamp)
        if self.sources.check(object_id, source, pose.seq, now):
            return True
        return self._hold(key, object_id, source, pose.seq, now, pose, item)

    def live_pose(
        self,
        object_id: str,
        payload: bytes,
        kind: Any,
        fmt: codec.Format,
        hlc: str,
        now: float,
        key: str = "",
        item: Any = None,
    ) -> Any:
        """Size, decode and :meth:`pose` of a live pose's payload in one call: the receivers' bulk path.

        Returns the pose decoded as ``kind`` (:class:`~roomsense.protocol.messages.Pose` or a copy of it
        with the same fields), or ``None`` when it is held (``(pose, item)`` comes back from :meth:`token`). The
        rules are :meth:`~.samples.SampleValidator.decode`'s and :meth:`pose`'s, written out for speed:
        the failing check is asked again for its reason and message.
        """
        max_payload, future_skew, past_skew, x_min, x_max, y_min, y_max = self._limits
        if len(payload) > max_payload:
            self.validator.check_size(payload)
        hot_kind, hot_fmt, decoder = self._hot
        if kind is not hot_kind or fmt != hot_fmt:
            decoder = self._decoder(kind, fmt)
        try:
            pose = decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            text = f"bad {fmt} payload for {getattr(kind, '__name__', kind)}: {exc}"
            raise SampleRefused(reason_of_decode_error(text), text) from None
        if pose.object != object_id:
            raise SampleRefused(reasons.UNDECODABLE, f"pose of {pose.object!r} published under object {object_id!r}")
        if self._verdicts.get(object_id, _UNSEEN) is not None:
            self.validator.check_object(object_id)
        try:  # a Zenoh timestamp's text is always "<u64>/<hex id>"; anything else has no source
            ntp, source = hlc.split("/", 1)
            stamp = int(ntp) * _NTP_FRACTION  # NTP64 / 2^32: seconds, to a microsecond (plenty for the skews)
        except ValueError:
            stamp, source = self._stamp(hlc)
        if not source:
            self._stamp("")
        seq, t = pose.seq, pose.time
        future = now + future_skew
        off = t - stamp
        if (
            seq > future * 1000.0
            or t > future
            or t < now - past_skew
            or off > future_skew
            or off < -future_skew
            or stamp > future
        ):
            self.validator.check_timing(seq, t, now, stamp)
        x, y = pose.x, pose.y
        if not (x_min <= x <= x_max and y_min <= y <= y_max):
            self.validator.check_place(x, y)
        entry = self._entries.get(object_id)
        if entry is not None and entry.source == source:  # the object's own agent, the usual case
            entry.heard = now
            if seq > entry.last_seq:
                entry.last_seq = seq
            return pose
        if self.sources.check(object_id, source, seq, now):
            return pose
        self._hold(key, object_id, source, seq, now, pose, item)
        return None

    def _decoder(self, kind: Any, fmt: str) -> Any:
        decoder = self._decoders.get((kind, fmt))
        if decoder is None:
            decoder = msgspec.json.Decoder(kind) if fmt == "json" else msgspec.msgpack.Decoder(kind)
            self._decoders[(kind, fmt)] = decoder
        self._hot = (kind, fmt, decoder)
        return decoder

    def event(self, object_id: str, event: Any, hlc: str, now: float, *, key: str = "", item: Any = None) -> bool:
        """A live object event: as :meth:`pose`."""
        self.validator.check_object(object_id)
        stamp, source = self._stamp(hlc)
        self.validator.check_event(event, now, stamp)
        if self.sources.check(object_id, source, event.seq, now):
            return True
        return self._hold(key, object_id, source, event.seq, now, event, item)

    def stream_event(self, event: Any, hlc: str, now: float) -> None:
        """A live context or floor event: its fields and timing (no object agent speaks for it)."""
        parsed = stamp_of(hlc) if hlc else None
        self.validator.check_event(event, now, None if parsed is None else parsed[0])

    def _stamp(self, hlc: str) -> tuple[float, str]:
        parsed = stamp_of(hlc) if hlc else None
        if parsed is None:
            raise SampleRefused(
                reasons.NO_TIMESTAMP,
                f"the sample carries no timestamp ({hlc[:80]!r}): its source cannot be known"
                if hlc
                else "the sample carries no timestamp: its source cannot be known",
            )
        return parsed

    def _hold(self, key: str, object_id: str, source: str, seq: int, now: float, message: Any, item: Any) -> bool:
        queue = self._held.get(object_id)
        if self._held_count >= self.max_held or (queue and now - queue[0].since > self.hold_s):
            raise self._no_agent(object_id)
        if queue is None:
            queue = self._held[object_id] = deque()
        queue.append(Held(key, object_id, source, seq, now, message, item))
        self._held_count += 1
        return False

    def _no_agent(self, object_id: str) -> SampleRefused:
        return SampleRefused(
            reasons.NO_AGENT,
            f"no live agent speaks for {object_id!r} (no liveliness token agents/object/{object_id} or"
            f" agents/terminal/{object_id} within {self.hold_s:g} s)",
        )

    def expire(self, now: float) -> list[tuple[str, SampleRefused]]:
        """Held samples whose object's token did not come within ``hold_s``: refused, as (key, why)."""
        refused: list[tuple[str, SampleRefused]] = []
        for object_id in [o for o, queue in self._held.items() if now - queue[0].since > self.hold_s]:
            queue = self._held.pop(object_id)
            self._held_count -= len(queue)
            why = self._no_agent(object_id)
            refused.extend((entry.key, why) for entry in queue)
        return refused

    @property
    def held(self) -> int:
        """Samples waiting for their object's token."""
        return self._held_count

    # ---------------------------------------------------------------- replayed messages

    def replayed(self, object_id: str, message: Any, now: float, *, replier: str | None = None) -> None:
        """A pose or event out of ``object_id``'s ring (a state reply from ``replier``); raises when refused.

        Checked like a live sample, except that it may be old. Its own ``hlc`` names the session that
        published it: that must be the replier (a ring holds its own agent's messages only), and
        the replier must be the source bound to the object, if one is.
        """
        validator = self.validator
        validator.check_object(object_id)
        if message.object != object_id:
            raise SampleRefused(reasons.UNDECODABLE, f"a message of {message.object!r} in {object_id!r}'s state reply")
        parsed = stamp_of(message.hlc) if message.hlc else None
        stamp = None if parsed is None else parsed[0]
        if hasattr(message, "x"):
            validator.check_pose(message, now, stamp, live=False)
        else:
            validator.check_event(message, now, stamp, live=False)
        answering = source_id(replier)
        if not answering:
            return
        if parsed is not None and parsed[1] != answering:
            raise SampleRefused(
                reasons.SPOOFED, f"{answering} answered for {object_id!r} with a message {parsed[1]} published"
            )
        bound = self.sources.source_of(object_id)
        if bound and bound != answering:
            raise SampleRefused(reasons.SPOOFED, f"{answering} answered for {object_id!r}, which {bound} speaks for")

    def state_reply(
        self,
        object_id: str,
        pose: Any,
        messages: Sequence[Any],
        now: float,
        *,
        replier: str | None,
        refused: Callable[[SampleRefused], None],
    ) -> list[Any] | None:
        """A whole state reply of ``object_id`` from ``replier`` (its latest pose and its ring's messages): the
        messages that count, or ``None`` when the reply does not count at all. Each refusal goes to ``refused``;
        an accepted reply binds the replier's session to the object."""
        try:
            if not self.sources.alive(object_id):
                why = f"a state reply for {object_id!r}, whose agent's token is not live"
                raise SampleRefused(reasons.NO_AGENT, why)
            if pose is not None:
                self.replayed(object_id, pose, now, replier=replier)
        except SampleRefused as refusal:
            refused(refusal)
            return None
        kept: list[Any] = []
        for message in messages:
            try:
                self.replayed(object_id, message, now, replier=replier)
            except SampleRefused as refusal:
                refused(refusal)
                continue
            kept.append(message)
        self.sources.bind(object_id, source_id(replier), now)
        return kept

    # ---------------------------------------------------------------- stats

    def stats(self) -> dict[str, Any]:
        """``held`` (samples waiting for a token) and ``conflicts`` (see :meth:`SourceRegistry.conflicts`)."""
        return {"held": self._held_count, "conflicts": self.sources.conflicts()}
