"""The location server of the paper's hybrid architecture (Fig. 1): TagList in, LocationEstimate out.

Two ways in: a queryable on ``<prefix>/location/estimate`` (the TagList is the query payload,
the reply is the LocationEstimate; ``?algorithm=ml`` overrides the terminal's algorithm) and a
subscriber on ``<prefix>/location/*/taglist``, whose estimates are published on
``<prefix>/location/<terminal>/estimate`` and as Poses on ``<prefix>/objects/<terminal>/pose``, so
the context agent, the history store and KQML see terminals like any other object.
Both are served off Zenoh's receive path by worker threads. A malformed or unusable TagList is
counted, logged and (for a query) answered with an error naming the problem; it never stops the server.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import zenoh

from roomsense.agents.runtime import Agent, Bus, Item, QueryRefused, Request, SampleWorker
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import ProtocolError
from roomsense.protocol.keys import check_chunk
from roomsense.protocol.location.algorithms import check_algorithm
from roomsense.protocol.location.estimator import LocationEstimator
from roomsense.protocol.messages import LocationEstimate, TagList

from .errors import TagListError
from .publish import publish_estimate, stamp_estimate
from .repository import load_estimator

log = logging.getLogger(__name__)


@dataclass
class ServerCounters:
    taglists: int = 0
    queries: int = 0
    estimates: int = 0
    rejected: int = 0
    empty: int = 0
    """Tag lists that read no tag at all (a terminal off the grid): no estimate, not an error."""


class LocationServer(Agent):
    """Locates one deployment's terminals; ``algorithm`` overrides every terminal's own."""

    kind = "location"

    def __init__(
        self,
        deployment: Deployment,
        *,
        agent_id: str = "main",
        algorithm: str | None = None,
        estimator: LocationEstimator | None = None,
        fmt: codec.Format = "json",
    ) -> None:
        super().__init__(deployment, agent_id)
        self.estimator = estimator or load_estimator(deployment)
        self.default_algorithm = check_algorithm(algorithm) if algorithm else None
        self.algorithms = {t.id: t.algorithm for t in deployment.terminals}
        self.fmt = fmt
        self.counters = ServerCounters()
        self._taglists: SampleWorker | None = None

    @property
    def query_key(self) -> str:
        return self.keys.location("estimate")

    # ---------------------------------------------------------------- the agent's hooks

    def declare(self, bus: Bus) -> None:
        self._taglists = bus.worker(self._on_taglist, name="location-taglists")
        bus.subscribe(self.keys.location("*", "taglist"), self._taglists.on_sample)
        bus.serve(self.query_key, self._answer, name="location-queries")

    def describe(self) -> str:
        return (
            f"location server {self.agent_id}: {len(self.estimator.repository)} tags, queryable {self.query_key}, "
            f"tag lists on {self.keys.location('*', 'taglist')}"
        )

    def drain(self, timeout: float = 5.0) -> bool:
        """Wait until every tag list received so far has been handled; False on timeout."""
        return self._taglists is None or self._taglists.drain(timeout)

    # ---------------------------------------------------------------- estimating

    def algorithm_for(self, terminal: str, override: str | None = None) -> str:
        if override:
            return check_algorithm(override)
        return self.default_algorithm or self.algorithms.get(terminal, "wa")

    def estimate(self, taglist: TagList, algorithm: str | None = None) -> LocationEstimate:
        """Estimate one terminal's position (raises a ProtocolError on an unusable tag list)."""
        check_chunk(taglist.terminal, "terminal id")
        return self.estimator.estimate(taglist, self.algorithm_for(taglist.terminal, algorithm))

    def handle_taglist(self, taglist: TagList) -> LocationEstimate:
        """Estimate and publish (estimate + pose); returns the published estimate."""
        estimate = self.estimate(taglist)
        published = publish_estimate(self.bus, estimate, room=self.deployment.room, fmt=self.fmt)
        self.counters.estimates += 1
        return published

    # ---------------------------------------------------------------- the two ways in

    def _on_taglist(self, item: Item) -> None:
        self.counters.taglists += 1
        try:
            taglist: TagList = codec.decode(item.payload, TagList, codec.format_of(item.encoding))
            key_terminal = self.keys.relative(item.key)[1]
            if taglist.terminal != key_terminal:
                raise TagListError(f"tag list names terminal {taglist.terminal!r}, the key {key_terminal!r}")
            if not taglist.tags:
                self.counters.empty += 1
                return
            self.handle_taglist(taglist)
        except (ProtocolError, TagListError) as exc:
            self.counters.rejected += 1
            log.warning("rejected tag list on %s: %s", item.key, exc)

    def _answer(self, request: Request) -> None:
        """Reply with the estimate in the server's format; a refusal is the bus's error reply."""
        self.counters.queries += 1
        query = request.query
        try:
            taglist = _query_taglist(query, self.query_key)
            estimate, _ = stamp_estimate(self.bus, self.estimate(taglist, request.params.get("algorithm")))
        except (ProtocolError, QueryRefused) as exc:
            self.counters.rejected += 1
            log.warning("rejected location query: %s", exc)
            raise
        except Exception:
            self.counters.rejected += 1
            raise
        query.reply(self.query_key, codec.encode(estimate, self.fmt), encoding=codec.encoding_for(estimate, self.fmt))
        self.counters.estimates += 1


def _query_taglist(query: zenoh.Query, key: str) -> TagList:
    payload = query.payload
    if payload is None:
        raise TagListError(f"{key}: the query carries no TagList payload")
    encoding = str(query.encoding) if query.encoding is not None else ""
    return codec.decode(payload.to_bytes(), TagList, codec.format_of(encoding))
