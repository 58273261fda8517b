"""One id, one agent: an object agent looks, now and then, for another live agent with its id.

The exclusive start (:meth:`~roomsense.agents.runtime.Agent.start`) refuses an agent whose token is
held already, but two agents started at once both find it free, and an agent started against a
router that was not yet linked to the room's finds nothing either. Zenoh reports a token once
however many sessions hold it, so the watch asks the object's own state queryable instead: every
live agent of the id answers, each reply naming its session (``replier_id``) and where its numbering
began (``seq_base``).

The look is itself a sign: it names the asker (``twin=<zenoh id>;base=<seq_base>``), so the agent
that answers learns of the other at once and says so even when the other stops right after.

When another agent answers, both say it loudly, and one of them stops: the one the room's context
agent does not listen to (``context/sources/<id>``: the session bound to the object), or,
when the context has not told them apart yet, the younger one (the later ``seq_base``, then the
larger Zenoh id): what the room already believes stays.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from roomsense.protocol.messages import SEQ_MAX
from roomsense.protocol.validation import source_id

log = logging.getLogger(__name__)

LOOKUP_S = 2.0


@dataclass(frozen=True, slots=True)
class Twin:
    """Another live agent with this object's id: its session and where its numbering began."""

    zid: str
    seq_base: int
    prefix: str
    """The room it speaks in (``<site>/<room>``)."""


def find_twins(session: zenoh.Session, state_key: str, seq_base: int) -> list[Twin]:
    """The other sessions whose agent answers ``state_key`` (an empty ring query: only who and ``seq_base``).

    ``state_key`` may name every room (``<site>/*/objects/<id>/state``): in a building an id is one object.
    """
    own = str(session.zid())
    twins: list[Twin] = []
    selector = f"{state_key}?since={SEQ_MAX};kind=events;twin={own};base={seq_base}"
    # Every agent's reply, not one per key: Zenoh's default consolidation would keep one of two equal keys.
    for reply in session.get(selector, timeout=LOOKUP_S, consolidation=zenoh.ConsolidationMode.NONE):
        if reply.ok is None:
            continue
        zid = source_id(None if reply.replier_id is None else str(reply.replier_id))
        if not zid or zid == own:
            continue
        try:
            base = int(json.loads(reply.ok.payload.to_bytes())["seq_base"])
        except (ValueError, KeyError, TypeError):
            base = 0
        twins.append(Twin(zid, base, str(reply.ok.key_expr).rsplit("/objects/", 1)[0]))
    return twins


def bound_source(session: zenoh.Session, prefix: str, object_id: str) -> str:
    """The session the room's context takes the object's samples from (``context/sources/<id>``; "" if none)."""
    for reply in session.get(f"{prefix}/context/sources/{object_id}", timeout=LOOKUP_S):
        if reply.ok is None:
            continue
        try:
            source = json.loads(reply.ok.payload.to_bytes()).get("source")
        except (ValueError, AttributeError):
            continue
        if source:
            return str(source)
    return ""


class TwinWatch:
    """Checks for twins every ``interval_s``; :attr:`verdict` is set when this agent is the one to stop."""

    def __init__(
        self,
        object_id: str,
        session: zenoh.Session,
        where: Callable[[], tuple[str, str]],
        seq_base: Callable[[], int],
    ) -> None:
        self.object_id = object_id
        self.session = session
        self._where = where
        self._seq_base = seq_base
        self.verdict: str | None = None
        """Why this agent must stop (another agent with its id stays), or ``None``."""
        self.twins_seen: set[str] = set()
        self.wake = threading.Event()
        """Set when another agent's look reached this one: the watch looks back at once."""

    def heard(self, params: dict[str, str]) -> None:
        """A state query's parameters: when another agent with this id asked, say so and look back soon."""
        zid = params.get("twin", "")
        if not zid or zid == str(self.session.zid()):
            return
        if zid not in self.twins_seen:
            self.twins_seen.add(zid)
            log.error(
                "%s: a second agent with the id %r is live in %s (zenoh %s, numbering from %s): one of the two"
                " stops, the one the room's context does not take samples from, else the younger",
                self.object_id,
                self.object_id,
                self._where()[0],
                zid,
                params.get("base", "?"),
            )
        self.wake.set()

    def check(self) -> str | None:
        """One look; returns (and keeps) the verdict when this agent must give way."""
        prefix, state_key = self._where()
        twins = find_twins(self.session, state_key, self._seq_base())
        if not twins:
            return None
        own = str(self.session.zid())
        bound = bound_source(self.session, prefix, self.object_id)
        mine = (self._seq_base(), own)
        for twin in twins:
            if twin.prefix != prefix:  # another room: each room's context takes its own; the older one stays
                stays = mine < (twin.seq_base, twin.zid)
                why = f"{'this agent' if stays else twin.zid} started first (the other speaks in {twin.prefix})"
            elif bound == own:
                stays = True
                why = f"the context of {prefix} takes this agent's samples"
            elif bound == twin.zid:
                stays = False
                why = f"the context of {prefix} takes {twin.zid}'s samples"
            else:
                stays = mine < (twin.seq_base, twin.zid)
                why = "this agent started first" if stays else f"{twin.zid} started first"
            if stays:
                if twin.zid not in self.twins_seen:
                    self.twins_seen.add(twin.zid)
                    log.error(
                        "%s: a second agent with the id %r is live in %s (zenoh %s, numbering from %d); %s, so that"
                        " one stops; the room's context refuses its samples meanwhile",
                        self.object_id,
                        self.object_id,
                        prefix,
                        twin.zid,
                        twin.seq_base,
                        why,
                    )
                continue
            self.verdict = (
                f"object {self.object_id} is live already in {prefix}: another agent (zenoh {twin.zid}, numbering"
                f" from {twin.seq_base}) answers for it and {why}; this one stops. Stop that one first, or give"
                " this one another id"
            )
            log.error("%s: %s", self.object_id, self.verdict)
            return self.verdict
        return None
