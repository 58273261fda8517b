"""A recorded message made live again: its time, sequence number, HLC and room rewritten for the replay.

Receivers check a live sample's ``time`` against their clock (``past_skew_s``) and against the sample's
own timestamp (``future_skew_s``), and bind an object to the session whose timestamps its samples carry.
A replayed sample gets a fresh timestamp from the replaying session, so each message is shifted by the
same offset as its timestamp (``new stamp - recorded stamp``): the gap between its ``time`` and its
timestamp is the recorded one, and the replaying session speaks for the recorded objects.

Sequence numbers of object streams and of context events are shifted by one constant per pass (an agent
numbers from its start time in ms, so a replay numbers like an agent started when the replay began, and
each ``--loop`` pass runs on above the last one); floor and location counters keep their numbers. A pose
inside an event (``pose``, ``last``) gets the new HLC of the pose sample that carried it, when that was
replayed, so the two can still be matched by ``hlc``.
"""

from __future__ import annotations

from typing import Any

import msgspec

from roomsense.protocol import codec
from roomsense.protocol.messages import AnyMessage, Pose

_SCHEMA = ";" + codec.SCHEMA_PREFIX
_replace = msgspec.structs.replace


def wire_copy(kind: Any) -> Any:
    """An untyped copy of a message struct: the same fields, defaults and tag, every field ``Any``.

    It decodes without the schema's checks (about half the time: receivers check what they get) and encodes
    back to the same bytes; made from the message's own fields, it follows the schema as it grows.
    """
    names = kind.__struct_fields__
    defaults = dict(zip(names[len(names) - len(kind.__struct_defaults__) :], kind.__struct_defaults__, strict=True))
    fields = [(name, Any, defaults[name]) if name in defaults else (name, Any) for name in names]
    config = kind.__struct_config__
    return msgspec.defstruct(f"{kind.__name__}Wire", fields, tag=config.tag, tag_field=config.tag_field)


POSE_WIRE = wire_copy(Pose)
POSE_ENCODINGS = {f"{codec.MIME[fmt]};{codec.SCHEMA_PREFIX}pose": fmt for fmt in ("json", "msgpack")}
_pose_decoders: dict[str, Any] = {
    "json": msgspec.json.Decoder(POSE_WIRE),
    "msgpack": msgspec.msgpack.Decoder(POSE_WIRE),
}
_decoders: dict[str, Any] = {"json": msgspec.json.Decoder(AnyMessage), "msgpack": msgspec.msgpack.Decoder(AnyMessage)}
_encoders: dict[str, Any] = {"json": msgspec.json.Encoder(), "msgpack": msgspec.msgpack.Encoder()}
HLC_KEPT = 4096
"""Recorded pose HLCs remembered with their new ones, for the poses events carry (a few seconds of a room)."""


class Retimer:
    """Rewrites recorded payloads for one replay: ``shift_seq`` (ms) and ``room`` are set per pass."""

    def __init__(self, *, room: str = "", recorded_room: str = "") -> None:
        self.room = room
        """The room written into poses (the target prefix's room), or ``""`` to keep theirs."""
        self.recorded_room = recorded_room
        self.shift_seq = 0
        self.seq_low: int | None = None
        self.seq_high: int | None = None
        """The smallest and largest shifted sequence numbers of this pass (for the next pass's shift)."""
        self._hlcs: dict[str, tuple[str, float]] = {}
        self._older: dict[str, tuple[str, float]] = {}
        """Two generations of recorded pose HLCs with their new HLC and offset: lookups see both."""

    def new_pass(self, shift_seq: int) -> None:
        self.shift_seq = shift_seq
        self.seq_low = self.seq_high = None

    def rewrite(self, payload: bytes, encoding: str, recorded: float, hlc: str, stamp: float, shift_seq: bool) -> bytes:
        """``payload`` recorded at ``recorded`` (its timestamp, Unix s), for a sample put with the timestamp ``hlc``.

        ``stamp`` is the new timestamp's Unix seconds. A payload that is no roomsense message (another
        schema, undecodable) is returned as it is.
        """
        offset = stamp - recorded
        fmt = POSE_ENCODINGS.get(encoding)
        if fmt is not None:  # the bulk of a room's traffic: decoded untyped
            try:
                pose = _pose_decoders[fmt].decode(payload)
                rewritten = self._pose(pose, offset, hlc, shift_seq)
            except (msgspec.DecodeError, msgspec.ValidationError, TypeError):
                pass  # not the pose its encoding says: the typed decoder judges it
            else:
                if pose.hlc and isinstance(pose.hlc, str):
                    self._remember(pose.hlc, hlc, offset)
                return _encoders[fmt].encode(rewritten)
        if _SCHEMA not in encoding:
            return payload
        fmt = "msgpack" if encoding.startswith("application/msgpack") else "json"
        try:
            message = _decoders[fmt].decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return payload
        if type(message) is Pose:
            rewritten = self._pose(message, offset, hlc, shift_seq)
            if message.hlc:
                self._remember(message.hlc, hlc, offset)
        else:
            rewritten = self._message(message, offset, hlc, shift_seq)
        return _encoders[fmt].encode(rewritten)

    def _pose(self, pose: Any, offset: float, hlc: str, shift_seq: bool) -> Any:
        """A pose sample (a :class:`Pose` or its :data:`POSE_WIRE` copy), rewritten in one call."""
        seq = pose.seq
        if shift_seq:
            seq += self.shift_seq
            low, high = self.seq_low, self.seq_high
            if low is None or seq < low:
                self.seq_low = seq
            if high is None or seq > high:
                self.seq_high = seq
        room = pose.room
        if self.room and room in ("", self.recorded_room):
            room = self.room
        t = pose.time + offset
        return _replace(pose, time=t if t > 0.0 else 0.0, hlc=hlc, seq=seq, room=room)

    def _message(self, message: Any, offset: float, hlc: str, shift_seq: bool) -> Any:
        changes: dict[str, Any] = {"time": max(0.0, message.time + offset)}
        if hasattr(message, "hlc"):
            changes["hlc"] = hlc
        if shift_seq:
            changes["seq"] = self._seq(message.seq)
        for field in ("pose", "last"):
            inner = getattr(message, field, None)
            if isinstance(inner, Pose):
                changes[field] = self._inner(inner, offset, hlc, shift_seq)
        return _replace(message, **changes)

    def _inner(self, pose: Pose, offset: float, hlc: str, shift_seq: bool) -> Pose:
        """A pose inside an event: the new HLC and offset of the pose sample that carried it, if replayed."""
        known = self._hlcs.get(pose.hlc) or self._older.get(pose.hlc)
        inner_hlc, inner_offset = known if known is not None else (hlc, offset)
        changes: dict[str, Any] = {"time": max(0.0, pose.time + inner_offset), "hlc": inner_hlc}
        if shift_seq and pose.seq:
            changes["seq"] = pose.seq + self.shift_seq
        if self.room and pose.room in ("", self.recorded_room):
            changes["room"] = self.room
        return _replace(pose, **changes)

    def _seq(self, seq: int) -> int:
        shifted = seq + self.shift_seq
        if self.seq_low is None or shifted < self.seq_low:
            self.seq_low = shifted
        if self.seq_high is None or shifted > self.seq_high:
            self.seq_high = shifted
        return shifted

    def _remember(self, recorded_hlc: str, hlc: str, offset: float) -> None:
        hlcs = self._hlcs
        hlcs[recorded_hlc] = (hlc, offset)
        if len(hlcs) >= HLC_KEPT:
            self._older, self._hlcs = hlcs, {}
