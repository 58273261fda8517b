"""A whole object agent from the deployment: its readers opened, its estimator and its KQML reporter."""

from __future__ import annotations

from collections.abc import Mapping
from contextlib import ExitStack

from roomsense.protocol.deployment import Deployment

from .agent import ObjectAgent
from .estimation import make_estimator
from .kqml_report import event_reporter
from .readers import open_readers


def build_object_agent(
    deployment: Deployment,
    object_id: str,
    *,
    readers: Mapping[str, str] | None = None,
    estimator: str = "",
    kqml_report: str = "",
    keepalive_s: float = 1.0,
    fmt: str = "json",
) -> ObjectAgent:
    """The agent of object ``object_id`` with its readers open, ready for ``run_agents``.

    ``readers``: reader id → spec, overriding the deployment's; ``estimator``: overrides the object's
    and the deployment's; ``kqml_report``: ``HOST:PORT`` of a KQML agent told every event, or empty.
    """
    obj = deployment.object(object_id)
    settings = deployment.agent
    estimate = make_estimator(deployment, obj, estimator or obj.estimator or settings.estimator)
    with ExitStack() as undo:
        reporter = event_reporter(deployment, kqml_report, obj.id)
        if reporter is not None:
            undo.callback(reporter.close)
        pool = open_readers(deployment, obj, readers, settings=settings)
        undo.callback(pool.close)
        agent = ObjectAgent(
            deployment,
            obj,
            estimate,
            settings=settings,
            readers=pool,
            keepalive_s=keepalive_s,
            fmt=fmt,
            reporter=reporter,
        )
        undo.pop_all()
    return agent
