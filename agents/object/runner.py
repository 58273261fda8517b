"""Runs one object agent: readers polled at ``scan_hz``, scans handed to :class:`ObjectAgent`."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from roomsense.agents.runtime.deployment import read_tag_map
from roomsense.agents.session import open_session, stamp
from roomsense.protocol.deployment import Deployment, ObjectConfig
from roomsense.protocol.messages import Scan

from .agent import ObjectAgent, ObjectAgentError
from .estimation import make_estimator
from .kqml_report import EventReporter
from .pool import Reader, ReaderPool

log = logging.getLogger(__name__)

SCAN_BUDGET = 0.8
"""Share of the scan period a cycle waits for its readers; the rest is for estimating and publishing."""


@dataclass
class ObjectAgentOptions:
    object_id: str
    readers: Mapping[str, str] = field(default_factory=dict)
    """Reader id → spec, overriding the deployment's reader specs."""
    estimator: str = ""
    kqml_report: str = ""
    """``HOST:PORT`` of a KQML facilitator to tell every event to, or empty."""
    keepalive_s: float = 1.0
    fmt: str = "json"
    duration_s: float | None = None
    zenoh: dict[str, Any] = field(default_factory=dict)


def reader_specs(obj: ObjectConfig, overrides: Mapping[str, str]) -> list[tuple[str, str]]:
    """``(reader id, spec)`` for each of the object's readers, with overrides applied."""
    known = {reader.id for reader in obj.readers}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ObjectAgentError(
            f"object {obj.id!r} has no reader {', '.join(unknown)} (its readers: {', '.join(sorted(known))})"
        )
    return [(reader.id, overrides.get(reader.id, reader.spec)) for reader in obj.readers]


def open_readers(
    deployment: Deployment, obj: ObjectConfig, specs: Sequence[tuple[str, str]]
) -> tuple[list[tuple[str, Reader]], dict[str, str]]:
    """Open a driver per reader; ``sim://`` readers read the object's simulated motion.

    A reader whose port cannot be opened yet is created closed and listed in
    the second result (id → reason): the agent starts with it down and keeps
    reopening it. A bad spec is an error.
    """
    from roomsense.agents.readers import ReaderDisconnected, open_reader

    tag_map = read_tag_map(deployment) or None
    simulated: Any = None
    opened: list[tuple[str, Reader]] = []
    down: dict[str, str] = {}
    try:
        for reader_id, spec in specs:
            source: Callable[[], Any] | None = None
            if spec.startswith("sim:"):
                if simulated is None:
                    from roomsense.agents.sim.motion import SimulatedObject

                    simulated = SimulatedObject(deployment, obj)
                source = _bind_reader(simulated, reader_id)
            kwargs: dict[str, Any] = {
                "reader_id": reader_id,
                "tag_map": tag_map,
                "carpet": obj.carpet,
                "source": source,
            }
            try:
                driver = open_reader(spec, **kwargs)
            except ReaderDisconnected as exc:
                driver = open_reader(spec, lazy=True, **kwargs)
                down[reader_id] = str(exc)
            opened.append((reader_id, driver))
    except BaseException:
        for _reader_id, driver in opened:
            driver.close()
        raise
    return opened, down


def _bind_reader(simulated: Any, reader_id: str) -> Callable[[], Any]:
    return lambda: simulated.read(reader_id)


def make_reporter(deployment: Deployment, target: str, object_id: str) -> EventReporter | None:
    """An :class:`EventReporter` telling the object's events to ``HOST:PORT``, or ``None`` without a target."""
    if not target:
        return None
    secret = deployment.kqml.secret
    if not secret and deployment.kqml.secret_file:
        path = deployment.resolve(deployment.kqml.secret_file)
        try:
            secret = path.read_text().strip()
        except OSError as exc:
            raise ObjectAgentError(f"cannot read kqml.secret_file {path}: {exc.strerror}") from None
    return EventReporter(target, object_id, secret=secret or None)


def run_object_agent(deployment: Deployment, options: ObjectAgentOptions, stop: threading.Event) -> ObjectAgent:
    """Run until ``stop`` is set (or ``duration_s`` has passed); returns the closed agent (for its counters)."""
    obj = deployment.object(options.object_id)
    settings = deployment.agent
    if settings.scan_hz <= 0:
        raise ObjectAgentError(f"agent.scan_hz must be > 0, got {settings.scan_hz}")
    period = 1.0 / settings.scan_hz
    estimator = make_estimator(deployment, obj, options.estimator or obj.estimator or settings.estimator)
    specs = reader_specs(obj, options.readers)
    reporter = make_reporter(deployment, options.kqml_report, obj.id)
    try:
        readers, down = open_readers(deployment, obj, specs)
    except BaseException:
        if reporter is not None:
            reporter.close()
        raise
    pool = ReaderPool(readers, reopen_min_s=settings.reopen_min_s, reopen_max_s=settings.reopen_max_s, down=down)
    ends_at = None if options.duration_s is None else time.monotonic() + options.duration_s
    try:
        with open_session(deployment, **options.zenoh) as session:
            agent = ObjectAgent(
                session,
                deployment.keys,
                obj,
                settings,
                estimator,
                keepalive_s=options.keepalive_s,
                fmt=options.fmt,
                reporter=reporter,
            )
            try:
                _scan_loop(agent, pool, period, stop, ends_at)
            finally:
                agent.close()
    finally:
        pool.close()
        if reporter is not None:
            reporter.close()
    return agent


def _scan_loop(
    agent: ObjectAgent, pool: ReaderPool, period: float, stop: threading.Event, ends_at: float | None
) -> None:
    next_at = time.monotonic()
    while not stop.is_set():
        if ends_at is not None and time.monotonic() >= ends_at:
            return
        unix, _hlc, timestamp = stamp(agent.session)
        result = pool.cycle(period * SCAN_BUDGET)
        scan = Scan(
            object=agent.object_id,
            seq=agent.next_scan_seq(),
            time=unix,
            reads=tuple(result.reads),
            failed=tuple(result.failed),
        )
        try:
            agent.process(scan, timestamp, changes=result.changes, readers_up=result.readers_up)
        except Exception:
            log.exception("%s: scan %d failed", agent.object_id, scan.seq)
        next_at += period
        delay = next_at - time.monotonic()
        if delay < -period:
            next_at = time.monotonic()
        elif delay > 0 and stop.wait(delay):
            return
