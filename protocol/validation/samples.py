"""What a sample must be to count: its size, its fields, its time and sequence number, its object id.

:class:`SampleValidator` holds a deployment's ``[validation]`` limits and the room's bounds and
raises :class:`~.reasons.SampleRefused` for a sample that breaks one:

* the payload is at most ``max_payload_bytes`` (checked before it is decoded);
* it decodes into its message, whose fields keep the protocol's limits
  (:mod:`roomsense.protocol.messages`: seq in ``[0, 2^63)``, finite coordinates, heading in
  ``[0, 360]``, sigmas ``>= 0``, bounded strings and lists);
* ``seq`` is not ahead of what an agent can have counted: agents start at their start time in
  milliseconds and count one per message, so a seq above the receiver's clock in ms (plus
  ``future_skew_s``) is a lie;
* ``time`` is at most ``future_skew_s`` ahead of the receiver's clock and within
  ``future_skew_s`` of the sample's own timestamp (its HLC time); a live sample is at most
  ``past_skew_s`` old (replayed history is older, and that is fine);
* a pose lies within the room's :class:`~.bounds.RoomBounds`;
* an object id is listed in ``[[objects]]`` or ``[[terminals]]``, or the deployment allows
  ad-hoc objects and it is a key chunk.

Every check takes the receiver's clock as an argument (``now``, Unix seconds): the module
reads no clock of its own.
"""

from __future__ import annotations

from typing import Any

from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.keys import check_chunk
from roomsense.protocol.messages import ObjectAppeared, ObjectLifted, ObjectMoved, ObjectPlaced, Pose

from . import reasons
from .bounds import RoomBounds
from .reasons import SampleRefused, reason_of_decode_error

_NTP_FRACTION = 2.0**-32
_ID_CACHE = 10_000
"""Object ids whose verdict is remembered; beyond, the cache starts over (a flood of ad-hoc ids)."""


def stamp_of(hlc: str) -> tuple[float, str] | None:
    """A timestamp's text ``<ntp64>/<zenoh id>`` as ``(unix seconds, zenoh id)``; ``None`` when it is not one."""
    ntp, sep, source = hlc.partition("/")
    if not sep or not source or len(ntp) > 20:
        return None
    try:
        value = int(ntp)
    except ValueError:
        return None
    return (value >> 32) + (value & 0xFFFFFFFF) * _NTP_FRACTION, source


class SampleValidator:
    """The checks of one deployment; pure, and cheap enough for every sample of a room."""

    def __init__(self, deployment: Deployment) -> None:
        settings = deployment.validation
        self.max_payload_bytes = settings.max_payload_bytes
        self.future_skew_s = settings.future_skew_s
        self.past_skew_s = settings.past_skew_s
        self.ad_hoc_objects = settings.ad_hoc_objects
        self.bounds = RoomBounds.of(deployment)
        self.listed = (
            frozenset(o.id for o in deployment.objects)
            | frozenset(t.id for t in deployment.terminals)
            | frozenset(deployment.visitors)
        )
        """The object ids the deployment names (objects, terminals, and a building's objects of other rooms)."""
        self.verdicts: dict[str, SampleRefused | None] = {}
        """The ids judged so far and their refusal (``None``: taken); see :meth:`check_object`."""

    # ---------------------------------------------------------------- payloads

    def check_size(self, payload: bytes | bytearray | memoryview) -> None:
        if len(payload) > self.max_payload_bytes:
            raise SampleRefused(
                reasons.TOO_LARGE,
                f"payload of {len(payload):,} bytes is over [validation] max_payload_bytes"
                f" ({self.max_payload_bytes:,})",
            )

    def decode(
        self, payload: bytes, kind: Any, fmt: codec.Format = "json", *, object_id: str | None = None, noun: str = ""
    ) -> Any:
        """``payload`` decoded as ``kind`` after its size check; with ``object_id``, it must name that object."""
        self.check_size(payload)
        try:
            message = codec.decode(payload, kind, fmt)
        except DecodeError as exc:
            text = str(exc)
            raise SampleRefused(reason_of_decode_error(text), text) from None
        if object_id is not None and message.object != object_id:
            raise SampleRefused(
                reasons.UNDECODABLE, f"{noun or 'message'} of {message.object!r} published under object {object_id!r}"
            )
        return message

    def recheck(self, message: Any) -> Any:
        """A message made in this process (a told pose) through the same decode-time checks as a received one."""
        return self.decode(codec.encode(message), type(message))

    # ---------------------------------------------------------------- ids

    def check_object(self, object_id: str) -> None:
        """An object id the room takes: listed, or ad hoc when the deployment allows it (and a key chunk)."""
        ids = self.verdicts
        if object_id in ids:
            refused = ids[object_id]
        else:
            refused = self._judge(object_id)
            if len(ids) >= _ID_CACHE:
                ids.clear()
            ids[object_id] = refused
        if refused is not None:
            raise refused

    def _judge(self, object_id: str) -> SampleRefused | None:
        if object_id in self.listed:
            return None
        if not self.ad_hoc_objects:
            return SampleRefused(
                reasons.UNKNOWN_OBJECT,
                f"object {object_id[:80]!r} is not in the deployment's [[objects]] or [[terminals]]"
                " (list it, or set [validation] ad_hoc_objects = true)",
            )
        try:
            check_chunk(object_id, "object id")
        except KeyExprError as exc:
            return SampleRefused(reasons.BAD_ID, str(exc))
        return None

    # ---------------------------------------------------------------- time and numbers

    def check_timing(self, seq: int, t: float, now: float, stamp: float | None, *, live: bool = True) -> None:
        """``seq`` and ``time`` against the receiver's clock ``now`` and the sample's HLC time ``stamp``."""
        future = self.future_skew_s
        if seq > (now + future) * 1000.0:
            raise SampleRefused(
                reasons.SEQ,
                f"seq {seq} is ahead of what any agent can have counted (the receiver's clock is {now * 1000:.0f} ms)",
            )
        if t > now + future:
            raise SampleRefused(
                reasons.TIME, f"time {t!r} is {t - now:.3g} s ahead of the receiver's clock (future_skew_s {future:g})"
            )
        if live and t < now - self.past_skew_s:
            raise SampleRefused(
                reasons.TIME,
                f"time {t!r} is {now - t:.3g} s behind the receiver's clock (past_skew_s {self.past_skew_s:g})",
            )
        if stamp is not None and (abs(t - stamp) > future or stamp > now + future):
            raise SampleRefused(
                reasons.TIMESTAMP,
                f"time {t!r} and its timestamp's time {stamp!r} differ by {t - stamp:.3g} s, or the timestamp is"
                f" ahead of the receiver's clock (future_skew_s {future:g})",
            )

    def check_place(self, x: float, y: float) -> None:
        if not self.bounds.contains(x, y):
            raise SampleRefused(reasons.BOUNDS, f"({x!r}, {y!r}) is outside the room: {self.bounds.describe()}")

    # ---------------------------------------------------------------- messages

    def check_pose(self, pose: Pose | Any, now: float, stamp: float | None, *, live: bool = True) -> None:
        """A decoded pose: its timing and its place (its fields were checked when it was decoded)."""
        self.check_timing(pose.seq, pose.time, now, stamp, live=live)
        bounds = self.bounds
        x, y = pose.x, pose.y
        if not (bounds.x_min <= x <= bounds.x_max and bounds.y_min <= y <= bounds.y_max):
            self.check_place(x, y)

    def check_event(self, event: Any, now: float, stamp: float | None, *, live: bool = True) -> None:
        """A decoded event (object, context or floor): its timing, and the place of a pose it carries."""
        self.check_timing(event.seq, event.time, now, stamp, live=live)
        inner: Pose | None = None
        if isinstance(event, ObjectAppeared | ObjectMoved | ObjectPlaced):
            inner = event.pose
        elif isinstance(event, ObjectLifted):
            inner = event.last
        if inner is not None:
            if inner.object != event.object:
                raise SampleRefused(
                    reasons.UNDECODABLE, f"the pose inside an event of {event.object!r} is {inner.object!r}'s"
                )
            self.check_timing(inner.seq, inner.time, now, None, live=False)
            self.check_place(inner.x, inner.y)
