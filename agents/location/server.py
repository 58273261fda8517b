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

from roomsense.agents.session import SampleWorker, decode_sample, parse_selector_params, reply_error
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import ProtocolError
from roomsense.protocol.keys import check_chunk
from roomsense.protocol.location.algorithms import check_algorithm
from roomsense.protocol.location.estimator import LocationEstimator
from roomsense.protocol.messages import LocationEstimate, TagList

from .errors import LocationAgentError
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


class LocationServer:
    """Serves one deployment's terminals; use as a context manager around an open session."""

    def __init__(
        self,
        deployment: Deployment,
        session: zenoh.Session,
        *,
        algorithm: str | None = None,
        estimator: LocationEstimator | None = None,
        fmt: codec.Format = "json",
    ) -> None:
        self.deployment = deployment
        self.keys = deployment.keys
        self.session = session
        self.estimator = estimator or load_estimator(deployment)
        self.default_algorithm = check_algorithm(algorithm) if algorithm else None
        self.algorithms = {t.id: t.algorithm for t in deployment.terminals}
        self.fmt = fmt
        self.counters = ServerCounters()
        self._taglists = SampleWorker(self._on_taglist_sample, name="location-taglists")
        self._queries = SampleWorker(self._on_query, name="location-queries")
        self._subscriber: zenoh.Subscriber | None = None
        self._queryable: zenoh.Queryable | None = None

    @property
    def query_key(self) -> str:
        return self.keys.location("estimate")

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
        published = publish_estimate(self.session, self.keys, estimate, room=self.deployment.room, fmt=self.fmt)
        self.counters.estimates += 1
        return published

    # ---------------------------------------------------------------- zenoh side

    def start(self) -> LocationServer:
        if self._subscriber is not None:
            raise LocationAgentError("the location server is already started")
        self._subscriber = self.session.declare_subscriber(self.keys.location("*", "taglist"), self._taglists)
        self._queryable = self.session.declare_queryable(self.query_key, self._queries)
        return self

    def close(self) -> None:
        for entity in (self._subscriber, self._queryable):
            if entity is not None:
                entity.undeclare()
        self._subscriber = self._queryable = None
        self._taglists.close()
        self._queries.close()

    def __enter__(self) -> LocationServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def drain(self, timeout: float = 5.0) -> bool:
        return self._taglists.drain(timeout) and self._queries.drain(timeout)

    def _on_taglist_sample(self, sample: zenoh.Sample) -> None:
        self.counters.taglists += 1
        try:
            taglist = decode_sample(sample, TagList)
            key_terminal = self.keys.relative(str(sample.key_expr))[1]
            if taglist.terminal != key_terminal:
                raise LocationAgentError(
                    f"{sample.key_expr}: tag list names terminal {taglist.terminal!r}, the key {key_terminal!r}"
                )
            if not taglist.tags:
                self.counters.empty += 1
                return
            self.handle_taglist(taglist)
        except (ProtocolError, LocationAgentError) as exc:
            self.counters.rejected += 1
            log.warning("rejected tag list: %s", exc)

    def _on_query(self, query: zenoh.Query) -> None:
        self.counters.queries += 1
        try:
            try:
                payload = query.payload
                if payload is None:
                    raise LocationAgentError(f"{self.query_key}: the query carries no TagList payload")
                encoding = str(query.encoding) if query.encoding is not None else ""
                taglist = codec.decode(payload.to_bytes(), TagList, codec.format_of(encoding))
                params = parse_selector_params(query)
                estimate = self.estimate(taglist, params.get("algorithm"))
                estimate, _ = stamp_estimate(self.session, estimate)
            except (ProtocolError, LocationAgentError) as exc:
                self.counters.rejected += 1
                log.warning("rejected location query: %s", exc)
                reply_error(query, str(exc))
                return
            except Exception as exc:
                self.counters.rejected += 1
                log.exception("location query failed")
                reply_error(query, f"the location server failed on this tag list: {type(exc).__name__}: {exc}")
                return
            query.reply(
                self.query_key, codec.encode(estimate, self.fmt), encoding=codec.encoding_for(estimate, self.fmt)
            )
            self.counters.estimates += 1
        finally:
            query.drop()
