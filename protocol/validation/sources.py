"""Who speaks for an object: the source bound to it while its agent's liveliness token lives.

A source is the Zenoh id in a sample's timestamp (``<ntp64>/<zenoh id>``): the session that
published it. :class:`SourceRegistry` is driven by two inputs, in the order the receiver
learns them:

* :meth:`~SourceRegistry.token`: a liveliness token ``agents/object/<id>`` or
  ``agents/terminal/<id>`` appeared or went;
* :meth:`~SourceRegistry.check`: a valid sample of an object from a source.

While an object's token lives, the first source heard for it is bound to it and every sample
from another source is refused as :data:`~.reasons.SPOOFED`; the first refusal of each
other source leaves a notice to log loudly (:meth:`~SourceRegistry.take_notices`: a second
agent with the object's id, or a stray publisher). When the token goes, the binding goes:
the bound source is *retired* and its samples still on their way are taken for ``linger_s``
more (they were published while it spoke for the object), but it binds nothing; after that
the object has no live agent.
A sample for an object whose token the receiver has not seen is not judged here:
:meth:`~SourceRegistry.check` answers ``False`` and the caller holds it until the token comes
(:class:`~.admission.Admission`) or refuses it as :data:`~.reasons.NO_AGENT`.

Zenoh reports a key's token once however many sessions declare it: a second agent declaring
a live object's token changes nothing the receiver can see, and the token goes only when the
last holder goes. So a bound source that has published nothing for ``rebind_after_s`` gives
way to another source whose sequence numbers run on above its last one (an agent restarted
while its old session was not yet known to be gone: a restart numbers from its start time
in milliseconds); the change is reported as a conflict too.

What this can tell apart is honest agents, a second agent with a live agent's id and a stray
script; it cannot stop a liar, who may forge any timestamp (docs/protocol.md says what an open
room guarantees). Pure and not thread-safe: the caller serialises access.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from . import reasons
from .reasons import SampleRefused

OTHERS_KEPT = 8
"""Refused sources remembered per object (with their counts) for the stats."""
NOTICES_KEPT = 100


@dataclass(slots=True)
class ObjectSources:
    """What the registry knows of one object."""

    kinds: set[str] = field(default_factory=set)
    """The token kinds alive for it (``object``, ``terminal``); empty: no live agent."""
    source: str = ""
    """The source bound to it ("" while none is)."""
    heard: float = 0.0
    """When the bound source was last heard (receiver's clock)."""
    last_seq: int = -1
    retired: dict[str, float] = field(default_factory=dict)
    """Sources that spoke for it before its token went, and until when their late samples count."""
    others: dict[str, int] = field(default_factory=dict)
    """Sources refused while another one was bound, with how many of their samples."""
    rebound: int = 0


class SourceRegistry:
    """The binding of objects to sources, from liveliness changes and samples."""

    def __init__(self, *, linger_s: float = 5.0, rebind_after_s: float = 10.0) -> None:
        self.linger_s = linger_s
        self.rebind_after_s = rebind_after_s
        self.entries: dict[str, ObjectSources] = {}
        """What the registry knows of each object (the admission's bulk path reads it for the usual case)."""
        self._notices: deque[str] = deque(maxlen=NOTICES_KEPT)

    # ---------------------------------------------------------------- tokens

    def token(self, kind: str, object_id: str, alive: bool, now: float) -> None:
        """``agents/<kind>/<object_id>`` appeared (``alive``) or went."""
        entry = self.entries.get(object_id)
        if alive:
            if entry is None:
                entry = self.entries[object_id] = ObjectSources()
            entry.kinds.add(kind)
            return
        if entry is None:
            return
        entry.kinds.discard(kind)
        if entry.kinds:
            return
        if entry.source:
            entry.retired[entry.source] = now + self.linger_s
        entry.source = ""
        entry.others.clear()
        entry.last_seq = -1

    def alive(self, object_id: str) -> bool:
        entry = self.entries.get(object_id)
        return entry is not None and bool(entry.kinds)

    def source_of(self, object_id: str) -> str:
        """The source bound to ``object_id`` ("" when none is)."""
        entry = self.entries.get(object_id)
        return "" if entry is None else entry.source

    # ---------------------------------------------------------------- samples

    def check(self, object_id: str, source: str, seq: int, now: float) -> bool:
        """True: the sample counts; False: no live token is known for the object. Raises when spoofed."""
        entry = self.entries.get(object_id)
        if entry is None:
            return False
        if source == entry.source:
            entry.heard = now
            if seq > entry.last_seq:
                entry.last_seq = seq
            return True
        if entry.retired:
            until = entry.retired.get(source)
            if until is not None:
                if now <= until:
                    return True
                del entry.retired[source]
            self._prune(entry, now)
        if not entry.kinds:
            return False
        if not entry.source:
            self._bind(entry, source, seq, now)
            return True
        if now - entry.heard > self.rebind_after_s and seq > entry.last_seq:
            self._notices.append(
                f"object {object_id!r}: {entry.source} was silent for {now - entry.heard:.1f} s and {source} counts"
                f" on above its seq {entry.last_seq}: {source} speaks for it now"
            )
            self._bind(entry, source, seq, now)
            entry.rebound += 1
            return True
        return self._refuse(object_id, entry, source)

    def bind(self, object_id: str, source: str, now: float) -> bool:
        """Bind ``source`` to a live, unbound object (what answered its state query at a rebuild); True if bound."""
        entry = self.entries.get(object_id)
        if entry is None or not entry.kinds or entry.source or not source:
            return False
        self._bind(entry, source, -1, now)
        return True

    def _bind(self, entry: ObjectSources, source: str, seq: int, now: float) -> None:
        entry.source = source
        entry.heard = now
        entry.last_seq = seq
        entry.others.pop(source, None)

    def _refuse(self, object_id: str, entry: ObjectSources, source: str) -> bool:
        others = entry.others
        seen = others.get(source)
        if seen is None:
            if len(others) >= OTHERS_KEPT:
                del others[min(others, key=others.__getitem__)]
            self._notices.append(
                f"object {object_id!r}: {source} publishes for it while {entry.source} speaks for it (a second agent"
                f" with the id {object_id!r}, or a stray publisher); {source}'s samples are refused"
            )
        others[source] = (seen or 0) + 1
        raise SampleRefused(
            reasons.SPOOFED,
            f"{object_id!r} is spoken for by {entry.source} while its agent's token lives; {source} may not",
        )

    def _prune(self, entry: ObjectSources, now: float) -> None:
        for source, until in list(entry.retired.items()):
            if until < now:
                del entry.retired[source]

    # ---------------------------------------------------------------- stats

    def conflicts(self) -> dict[str, dict[str, Any]]:
        """Objects another source tried to speak for: ``{object: {"source": bound, "others": {source: samples}}}``."""
        return {
            object_id: {"source": entry.source, "others": dict(entry.others), "rebound": entry.rebound}
            for object_id, entry in sorted(self.entries.items())
            if entry.others or entry.rebound
        }

    def take_notices(self) -> list[str]:
        """What to log loudly since the last call: new conflicts and moved bindings."""
        notices = list(self._notices)
        self._notices.clear()
        return notices

    def __len__(self) -> int:
        return len(self.entries)
