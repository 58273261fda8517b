"""One way to write an agent: a class with a few hooks, run by the runtime.

An agent says what it declares on the bus (:meth:`Agent.declare`), may have a
main loop (:meth:`Agent.run`, by default it waits for the stop) and releases
what it holds at the end (:meth:`Agent.stop`). Everything else is the
runtime's, once for every agent:

1. :func:`run_agents` opens the session from the deployment's ``[zenoh]``
   (command-line overrides win; in the secure profile one session per agent, each
   as the agent's own identity) and installs the SIGINT/SIGTERM handlers;
2. :meth:`Agent.start` calls ``declare(bus)``, then declares the liveliness
   token ``<prefix>/agents/<kind>/<id>``: when others see the token, what the
   agent serves is already there;
3. the agent says who it is (:meth:`Agent.describe`) and runs until a signal,
   ``--duration`` or the end of its own loop;
4. :meth:`Agent.close` undeclares the token first (the room learns at once that
   the agent leaves), lets the agent wait for what is still on its way
   (``quiesce()``), undeclares its inputs (subscribers and queryables: nothing new
   comes in), lets its workers finish what they hold, calls ``stop()`` and
   undeclares its outputs (publishers) last, so ``stop()`` can still publish;
5. the session is closed.

A :class:`Bus` is the agent's view of its session: it declares on the agent's
behalf and remembers what, so nothing is left declared and no callback runs on
Zenoh's own thread (queries and samples go through
:class:`~.worker.SampleWorker` threads).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import zenoh

from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import ProtocolError
from roomsense.protocol.keys import Keys

from .errors import AgentError, QueryRefused, StoppedWaiting
from .identity import own_identity, secure_profile
from .lifetime import stop_on_signals
from .session import open_session, put_message, query_params, reply_error, reply_json, stamp
from .worker import SampleWorker

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Request:
    """A query as an answer function sees it."""

    key: str
    """The key expression asked (it may hold wildcards)."""
    params: dict[str, str]
    """The selector's parameters (``;`` or ``&`` separated)."""
    query: zenoh.Query
    """The Zenoh query itself, for its payload or for replies of one's own."""
    prefix: str

    @property
    def path(self) -> list[str]:
        """The chunks of :attr:`key` below the deployment prefix; a key outside it is refused."""
        head = self.prefix + "/"
        if not self.key.startswith(head):
            raise QueryRefused(f"key {self.key!r} is not under prefix {self.prefix!r}")
        return self.key[len(head) :].split("/")


class Replies(list[tuple[str, Any]]):
    """Several replies to one query, ``(key, value)`` each: a wildcard asked of a queryable that answers key by key
    gets one reply per concrete key it matches, as a Zenoh storage answers (each key under the asked one)."""


Answer = Callable[[Request], Any]


class Bus:
    """One agent's session and everything it declared on it, undeclared in order on close."""

    def __init__(self, session: zenoh.Session, keys: Keys, name: str) -> None:
        self.session = session
        self.keys = keys
        self.name = name
        self._inputs: list[Any] = []
        self._pulled: list[Any] = []
        self._workers: list[SampleWorker] = []
        self._outputs: list[Any] = []
        self._token: zenoh.LivelinessToken | None = None

    # ---------------------------------------------------------------- declaring

    def worker(self, handler: Callable[[Any], None] | None = None, **options: Any) -> SampleWorker:
        """A :class:`SampleWorker` closed with the bus (after the inputs that feed it are undeclared)."""
        options.setdefault("name", f"{self.name}-worker")
        worker = SampleWorker(handler, **options)
        self._workers.append(worker)
        return worker

    def subscribe(self, key: str, callback: Callable[[zenoh.Sample], None]) -> zenoh.Subscriber:
        """A subscriber on ``key``; ``callback`` runs on Zenoh's thread (a worker's ``push`` or ``on_sample``)."""
        subscriber = self.session.declare_subscriber(key, callback)
        self._inputs.append(subscriber)
        return subscriber

    def pull(self, key: str, worker: SampleWorker, *, capacity: int = 50_000) -> zenoh.Subscriber:
        """A subscriber whose samples queue in a FIFO channel of ``capacity``, emptied by ``worker.pull``."""
        subscriber = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
        self._pulled.append(subscriber)
        worker.pull(subscriber)
        return subscriber

    def watch_tokens(self, key: str, callback: Callable[[zenoh.Sample], None], *, history: bool = False) -> Any:
        """A liveliness subscriber: ``callback`` gets a PUT when a token appears and a DELETE when it goes.

        With ``history`` the tokens already there are reported as PUTs at once, too.
        """
        subscriber = self.session.liveliness().declare_subscriber(key, callback, history=history)
        self._inputs.append(subscriber)
        return subscriber

    def serve(self, key: str, answer: Answer, *, inline: bool = False, name: str = "") -> zenoh.Queryable:
        """A queryable on ``key`` answered by ``answer(request)``, on a worker thread (``inline``: on Zenoh's).

        The answer's value is the reply (JSON; ``bytes`` are sent as they are), :class:`Replies` for one
        reply per key, or ``None`` when it replied itself. A :class:`~.errors.QueryRefused` or a protocol
        error becomes an error reply with its message; anything else is logged and answered as an internal
        error. The query is always finalized.
        """
        prefix = self.keys.prefix

        def handle(query: zenoh.Query) -> None:
            key_asked = str(query.key_expr)
            try:
                value = answer(Request(key_asked, query_params(query), query, prefix))
                if isinstance(value, Replies):
                    for key, each in value:
                        reply_json(query, key, each)
                elif value is not None:
                    reply_json(query, key_asked, value)
            except (QueryRefused, ProtocolError) as exc:
                reply_error(query, str(exc))
            except Exception as exc:
                log.exception("%s: query %s failed", self.name, query.selector)
                reply_error(query, f"internal error: {type(exc).__name__}: {exc}")
            finally:
                query.drop()

        callback: Callable[[zenoh.Query], None] = handle
        if not inline:
            callback = self.worker(handle, max_pending=1000, name=name or f"{self.name}-queries").push
        queryable = self.session.declare_queryable(key, callback)
        self._inputs.append(queryable)
        return queryable

    def publisher(self, key: str, **options: Any) -> zenoh.Publisher:
        """A declared publisher on ``key`` (Zenoh's options: ``congestion_control``, ``express`` …)."""
        publisher = self.session.declare_publisher(key, **options)
        self._outputs.append(publisher)
        return publisher

    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        """The agent's liveliness token; undeclared first on close."""
        if self._token is not None:
            raise AgentError(f"{self.name} already holds a liveliness token")
        self._token = self.session.liveliness().declare_token(key)
        return self._token

    # ---------------------------------------------------------------- using

    def stamp(self) -> tuple[float, str, zenoh.Timestamp]:
        """A fresh HLC timestamp: ``(unix seconds, hlc string, timestamp)``."""
        return stamp(self.session)

    def put(
        self, key: str, message: Any, *, fmt: codec.Format = "json", timestamp: zenoh.Timestamp | None = None
    ) -> None:
        """Put ``message`` on ``key`` with its roomsense encoding and an HLC timestamp."""
        put_message(self.session, key, message, fmt=fmt, timestamp=timestamp)

    # ---------------------------------------------------------------- closing

    def undeclare_token(self) -> None:
        token, self._token = self._token, None
        if token is not None:
            _undeclare(self.name, [token])

    def close_inputs(self) -> None:
        """Undeclare subscribers and queryables, let the workers finish (pulled channels last), undeclare those."""
        inputs, self._inputs = self._inputs, []
        _undeclare(self.name, reversed(inputs))
        workers, self._workers = self._workers, []
        for worker in workers:
            worker.close()
        pulled, self._pulled = self._pulled, []
        _undeclare(self.name, pulled)

    def close(self) -> None:
        """Undeclare everything still declared: token, inputs, workers, then the publishers."""
        self.undeclare_token()
        self.close_inputs()
        outputs, self._outputs = self._outputs, []
        _undeclare(self.name, reversed(outputs))


def _undeclare(name: str, entities: Iterable[Any]) -> None:
    for entity in entities:
        try:
            entity.undeclare()
        except Exception as exc:  # already gone with its session
            log.debug("%s: undeclare: %s", name, exc)


class Agent(ABC):
    """An agent of the room. Subclasses set :attr:`kind` and implement :meth:`declare`.

    Tests and programs drive one directly (``agent.start(session)`` … ``agent.close()``,
    or ``with Agent(...).start(session):``); :func:`run_agents` does it for the CLI.
    """

    kind: ClassVar[str]
    """The agent's kind: its liveliness token is ``<prefix>/agents/<kind>/<id>``."""
    exclusive: ClassVar[bool] = False
    """Only one agent of this kind and id may be live: a second one waits for the first one's token to go (a
    killed agent's token outlives it by Zenoh's lease, 10 s), and is refused if it stays."""
    exclusive_wait_s: ClassVar[float] = 12.0

    def __init__(self, deployment: Deployment, agent_id: str = "main") -> None:
        self.deployment = deployment
        self.keys: Keys = deployment.keys
        self.agent_id = agent_id
        self._bus: Bus | None = None

    # ---------------------------------------------------------------- hooks

    @abstractmethod
    def declare(self, bus: Bus) -> None:
        """Declare what the agent serves and listens to; open what it needs (devices, databases)."""

    def run(self, stop: threading.Event) -> None:
        """The agent's main loop, until ``stop`` is set. The default has none: it waits."""
        stop.wait()

    def quiesce(self) -> None:  # noqa: B027 - a hook most agents do not need
        """Wait for what is still on its way to the agent (its inputs are still declared); called at close."""

    def stop(self) -> None:  # noqa: B027 - a hook most agents do not need
        """Release what the agent holds; called after its inputs are undeclared and drained."""

    def describe(self) -> str:
        """One line saying who the agent is and what it serves, printed when it starts."""
        return f"{self.kind} agent {self.agent_id} on {self.keys.prefix}"

    # ---------------------------------------------------------------- lifetime

    @property
    def bus(self) -> Bus:
        if self._bus is None:
            raise AgentError(f"{self.kind} agent {self.agent_id} is not started (call start(session) first)")
        return self._bus

    @property
    def session(self) -> zenoh.Session:
        return self.bus.session

    @property
    def started(self) -> bool:
        return self._bus is not None

    @property
    def token_key(self) -> str:
        return self.keys.agent(self.kind, self.agent_id)

    def start(self, session: zenoh.Session, *, token: bool = True, stop: threading.Event | None = None) -> Self:
        """Declare on ``session``, then the liveliness token (unless ``token`` is False).

        An exclusive agent first waits for another holder of its token to go; a set ``stop`` ends that wait.
        """
        if self._bus is not None:
            raise AgentError(f"{self.kind} agent {self.agent_id} is already started")
        if token and self.exclusive:
            self._wait_for_the_token(session, stop or threading.Event())
        self._bus = Bus(session, self.keys, f"{self.kind}/{self.agent_id}")
        try:
            self.declare(self._bus)
            if token:
                self._bus.declare_token(self.token_key)
        except BaseException:
            self.close()
            raise
        return self

    def _wait_for_the_token(self, session: zenoh.Session, stop: threading.Event) -> None:
        """Return once no other agent holds this agent's token; raise if one still does after the wait."""
        deadline = time.monotonic() + self.exclusive_wait_s
        said = False
        while True:
            holders = [reply for reply in session.liveliness().get(self.token_key, timeout=1.0) if reply.ok]
            if not holders:
                return
            if time.monotonic() >= deadline:
                raise AgentError(
                    f"{self.kind} {self.agent_id} is live already: {self.token_key} is held by another agent "
                    f"(still after {self.exclusive_wait_s:g} s); stop that one first, or give this one another id"
                )
            if not said:
                log.warning(
                    "%s: another agent holds %s; waiting up to %g s for it to go (a killed agent's token outlives it)",
                    self.kind,
                    self.token_key,
                    self.exclusive_wait_s,
                )
                said = True
            if stop.wait(0.5):
                raise StoppedWaiting(f"stopped while waiting for another agent's {self.token_key} to go")

    def close(self) -> None:
        """Token, :meth:`quiesce`, inputs, workers, :meth:`stop`, outputs; safe to call twice."""
        bus = self._bus
        if bus is None:
            return
        try:
            bus.undeclare_token()
            self.quiesce()
            bus.close_inputs()
            self.stop()
        finally:
            bus.close()
            self._bus = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def where(deployment: Deployment, session: zenoh.Session, connect: Iterable[str]) -> str:
    """One line for an agent process's start: its deployment, and the session it opened (its id, its router)."""
    folder = deployment.root or "(given in code)"
    routers = ", ".join(str(zid) for zid in session.info.routers_zid()) or "none yet"
    endpoints = ", ".join(connect) or "none"
    return f"deployment {folder} ({deployment.keys.prefix}); zenoh {session.zid()} via {endpoints} to router {routers}"


def say(text: str) -> None:
    """How an agent process speaks to its operator: one line on stdout, flushed."""
    print(f"roomsense {text}", flush=True)


def run_agents(
    agents: Agent | Iterable[Agent],
    *,
    overrides: Mapping[str, Any] | None = None,
    duration_s: float | None = None,
    announce: Callable[[str], None] = say,
) -> None:
    """Run agents of one deployment in this process on one session until a signal, ``duration_s`` or their end.

    In the secure profile every agent gets a session of its own, as its own identity (unless ``overrides``
    name one ``as_agent`` for all).

    Each agent's :meth:`Agent.run` gets a thread of its own; the main thread waits for
    SIGINT/SIGTERM. When every loop has returned, or one raised, the others are stopped
    too; agents are closed in the reverse order of their start, then the session. The
    first exception an agent's loop raised is raised again.
    """
    agents = [agents] if isinstance(agents, Agent) else list(agents)
    if not agents:
        raise AgentError("no agent to run")
    stop = threading.Event()
    failures: list[BaseException] = []

    def loop(agent: Agent) -> None:
        try:
            agent.run(stop)
        except (AgentError, ProtocolError) as exc:  # a user's error: the caller says it, without a traceback
            failures.append(exc)
            log.debug("%s agent %s stopped: %s", agent.kind, agent.agent_id, exc, exc_info=True)
            stop.set()
        except BaseException as exc:
            failures.append(exc)
            log.exception("%s agent %s stopped on an error", agent.kind, agent.agent_id)
            stop.set()

    deployment = agents[0].deployment
    overrides = dict(overrides or {})
    try:
        with stop_on_signals(stop), contextlib.ExitStack() as sessions:
            placed: list[tuple[zenoh.Session, Agent]] = []
            opened: dict[str, zenoh.Session] = {}
            for agent in agents:
                # one session per identity: in the secure profile each agent speaks as itself (the open one: one)
                identity = _identity_of(agent, overrides)
                if identity not in opened:
                    given = {"as_agent": (agent.kind, agent.agent_id), **overrides}
                    session = sessions.enter_context(
                        open_session(agent.deployment, announce=announce, stop=stop, **given)
                    )
                    said = where(agent.deployment, session, overrides.get("connect") or deployment.zenoh.connect)
                    announce(f"{said}, as {identity}" if identity else said)
                    opened[identity] = session
                placed.append((opened[identity], agent))
            _run_on(placed, stop, loop, duration_s, announce)
    except StoppedWaiting as exc:  # a signal during a wait for the router or for a token: a wish, not a failure
        announce(str(exc))
        return
    if failures:
        raise failures[0]


def _identity_of(agent: Agent, overrides: Mapping[str, Any]) -> str:
    """The identity ``agent``'s session takes: its own in the secure profile, one for all in an open one."""
    if "as_agent" in overrides or secure_profile(agent.deployment) is None:
        return ""
    return own_identity(agent.deployment, (agent.kind, agent.agent_id))


def _run_on(
    placed: list[tuple[zenoh.Session, Agent]],
    stop: threading.Event,
    loop: Callable[[Agent], None],
    duration_s: float | None,
    announce: Callable[[str], None],
) -> None:
    """Start each agent on its session, run each loop in a thread until ``stop``, then close them in reverse."""
    started: list[Agent] = []
    threads: list[threading.Thread] = []
    try:
        for session, agent in placed:
            agent.start(session, stop=stop)
            started.append(agent)
            announce(agent.describe())
        for agent in started:
            thread = threading.Thread(target=loop, args=(agent,), name=f"{agent.kind}-{agent.agent_id}", daemon=True)
            thread.start()
            threads.append(thread)
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not stop.wait(0.1):
            if deadline is not None and time.monotonic() >= deadline:
                break
            if not any(thread.is_alive() for thread in threads):
                break
    finally:
        stop.set()
        for thread in threads:
            thread.join(10.0)
        for agent in reversed(started):
            try:
                agent.close()
            except Exception:
                log.exception("closing %s agent %s failed", agent.kind, agent.agent_id)


__all__ = ["Agent", "Answer", "Bus", "Replies", "Request", "run_agents", "say"]
