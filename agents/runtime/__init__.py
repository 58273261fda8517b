"""The ground floor of :mod:`roomsense.agents`: what every agent shares, once.

=====================  =====================================================================
module                 what
=====================  =====================================================================
:mod:`.agent`          :class:`Agent` (hooks: declare, run, stop), :class:`Bus`, :func:`run_agents`
:mod:`.session`        opening sessions; stamp, put, decode, query parameters, JSON replies
:mod:`.zenoh_config`   a deployment's ``[zenoh]`` as a ``zenoh.Config``
:mod:`.router`         the room's router, in-process
:mod:`.worker`         :class:`SampleWorker`: callbacks off Zenoh's thread, in batches
:mod:`.garbage`        :class:`GarbageCounter`: bad samples counted per reason and logged
:mod:`.batch`          :class:`BatchWriter`: items committed in batches on a thread of its own
:mod:`.sqlite`         WAL connections and migrations
:mod:`.endpoints`      ``HOST:PORT`` and shared secrets
:mod:`.deployment`     reading a deployment and its tag map from disk
:mod:`.kqml`           the KQML facilitator on a thread, tells to a remote facilitator
:mod:`.devices`        the device grammar and registry, the reader driver base, serial transports
:mod:`.launcher`       supervised child processes for ``roomsense up``
:mod:`.lifetime`       signals and stop events
:mod:`.watchers`       callbacks told what changed, called outside the caller's lock
:mod:`.stamps`         HLC stamps of derived events, kept until the event is put
:mod:`.identity`       who this process is in the secure profile, and its credentials
:mod:`.credentials`    making a secure deployment's CA, certificates and passwords
:mod:`.errors`         the package's exception hierarchy
=====================  =====================================================================

Wings (``object``, ``context``, ``history``, ``floor``, ``location``, ``building``, ``web``, ``recording``,
``readers``, ``sim``) import this package, :mod:`roomsense.protocol` and (the context and building wings)
:mod:`roomsense.kqml`; never each other.
"""

from .agent import Agent, Bus, Replies, Request, run_agents, say
from .batch import BatchWriter
from .deployment import load_deployment, read_tag_map
from .endpoints import parse_host_port, read_secret
from .errors import (
    AgentError,
    DatabaseError,
    LauncherError,
    QueryRefused,
    SessionError,
    SimulationError,
    UsageError,
)
from .garbage import GarbageCounter
from .lifetime import run_until_signal, stop_on_signals
from .router import open_router, router_endpoints, serve_router
from .session import (
    JSON_ENCODING,
    decode_object_message,
    decode_sample,
    open_session,
    put_message,
    query_params,
    reply_error,
    reply_json,
    stamp,
)
from .worker import Item, SampleWorker
from .zenoh_config import router_config, zenoh_config

__all__ = [
    "JSON_ENCODING",
    "Agent",
    "AgentError",
    "BatchWriter",
    "Bus",
    "DatabaseError",
    "GarbageCounter",
    "Item",
    "LauncherError",
    "QueryRefused",
    "Replies",
    "Request",
    "SampleWorker",
    "SessionError",
    "SimulationError",
    "UsageError",
    "decode_object_message",
    "decode_sample",
    "load_deployment",
    "open_router",
    "open_session",
    "parse_host_port",
    "put_message",
    "query_params",
    "read_secret",
    "read_tag_map",
    "reply_error",
    "reply_json",
    "router_config",
    "router_endpoints",
    "run_agents",
    "run_until_signal",
    "say",
    "serve_router",
    "stamp",
    "stop_on_signals",
    "zenoh_config",
]
