"""The Zenoh session layer every agent shares.

It turns a deployment's ``[zenoh]`` table (plus command-line overrides) into a
``zenoh.Config``, opens sessions, stamps and publishes messages with the
roomsense encoding, moves samples off Zenoh's receive path onto a worker
thread, answers queries with JSON and waits for SIGINT/SIGTERM.

Zenoh rules this module encodes: multicast scouting is off and
``scouting/delay`` is 0 unless the deployment turns scouting on; clients and
peers do not timestamp samples, so every put carries
``session.new_timestamp()``; a slow callback blocks the session, so callbacks
only enqueue (:class:`SampleWorker`); sessions are closed by their owner,
never inside a callback.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment, ZenohConfig
from roomsense.protocol.errors import DecodeError
from roomsense.protocol.keys import Keys

from .errors import AgentError

log = logging.getLogger(__name__)

JSON_ENCODING = "application/json"

RECONNECT = {"period_init_ms": 200, "period_max_ms": 2000, "period_increase_factor": 2}
"""How fast a client retries its router after losing it: from 0.2 s, doubling, at most every 2 s."""


class SessionError(AgentError):
    """A Zenoh session could not be configured or opened."""


# ---------------------------------------------------------------- configuration


def _insert(conf: zenoh.Config, path: str, value: Any) -> None:
    try:
        conf.insert_json5(path, json.dumps(value))
    except Exception as exc:  # zenoh raises its own ZError for a bad value
        raise SessionError(f"zenoh config {path} = {value!r} rejected: {exc}") from exc


def _resolve(deployment: Deployment | None, path: str) -> str:
    if not path:
        return path
    return str(deployment.resolve(path)) if deployment is not None else path


def zenoh_config(
    deployment: Deployment | None = None,
    *,
    mode: str | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    config_file: str | None = None,
) -> zenoh.Config:
    """A ``zenoh.Config`` from the deployment's ``[zenoh]`` table; explicit arguments win.

    With a config file (argument or ``zenoh.config_file``), the file is the
    base and only ``mode``/``connect``/``listen`` given here are applied on
    top: the file is authoritative for everything else (TLS, ACLs, scouting).
    """
    settings = deployment.zenoh if deployment is not None else ZenohConfig()
    file = config_file or _resolve(deployment, settings.config_file)
    if file:
        try:
            conf = zenoh.Config.from_file(str(file))
        except Exception as exc:
            raise SessionError(f"cannot load zenoh config file {file}: {exc}") from exc
        if mode:
            _insert(conf, "mode", mode)
        if connect is not None:
            _insert(conf, "connect/endpoints", list(connect))
        if listen is not None:
            _insert(conf, "listen/endpoints", list(listen))
        return conf

    conf = zenoh.Config()
    _insert(conf, "mode", mode or settings.mode)
    _insert(conf, "connect/endpoints", list(settings.connect if connect is None else connect))
    _insert(conf, "listen/endpoints", list(settings.listen if listen is None else listen))
    _insert(conf, "scouting/multicast/enabled", settings.multicast_scouting)
    _insert(conf, "scouting/delay", 0)
    _insert(conf, "connect/retry", RECONNECT)
    tls = settings.tls
    if tls is not None:
        for name in (
            "root_ca_certificate",
            "listen_certificate",
            "listen_private_key",
            "connect_certificate",
            "connect_private_key",
        ):
            value = getattr(tls, name)
            if value:
                _insert(conf, f"transport/link/tls/{name}", _resolve(deployment, value))
        if tls.enable_mtls:
            _insert(conf, "transport/link/tls/enable_mtls", True)
    auth = settings.auth
    if auth is not None:
        if auth.user:
            _insert(conf, "transport/auth/usrpwd/user", auth.user)
        if auth.password:
            _insert(conf, "transport/auth/usrpwd/password", auth.password)
        if auth.dictionary_file:
            _insert(conf, "transport/auth/usrpwd/dictionary_file", _resolve(deployment, auth.dictionary_file))
    return conf


def router_config(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> zenoh.Config:
    """The room router's config: mode ``router`` on ``zenoh.router_listen`` (or ``listen``), connecting nowhere."""
    settings = deployment.zenoh if deployment is not None else ZenohConfig()
    return zenoh_config(
        deployment, mode="router", connect=[], listen=list(settings.router_listen if listen is None else listen)
    )


def overrides_from_args(args: Any) -> dict[str, Any]:
    """The ``zenoh_config`` keyword overrides named by the shared CLI flags (``--mode/--connect/--listen/--config``)."""
    overrides: dict[str, Any] = {}
    for name, key in (("mode", "mode"), ("connect", "connect"), ("listen", "listen"), ("config", "config_file")):
        value = getattr(args, name, None)
        if value:
            overrides[key] = value
    return overrides


def open_session(deployment: Deployment | None = None, **overrides: Any) -> zenoh.Session:
    """Open a session for the deployment; the caller closes it (``with open_session(d) as session:``)."""
    conf = zenoh_config(deployment, **overrides)
    try:
        return zenoh.open(conf)
    except Exception as exc:
        raise SessionError(f"cannot open zenoh session: {exc}") from exc


# ---------------------------------------------------------------- publishing


def stamp(session: zenoh.Session) -> tuple[float, str, zenoh.Timestamp]:
    """A fresh HLC timestamp from the session: ``(unix seconds, hlc string, timestamp)``."""
    timestamp = session.new_timestamp()
    return timestamp.get_time_as_ntp64().as_secs_f64(), str(timestamp), timestamp


def unix_seconds(timestamp: zenoh.Timestamp) -> float:
    """A Zenoh timestamp as Unix seconds."""
    return timestamp.get_time_as_ntp64().as_secs_f64()


def put_message(
    target: zenoh.Session | zenoh.Publisher,
    key: str,
    message: Any,
    *,
    fmt: codec.Format = "json",
    timestamp: zenoh.Timestamp | None = None,
) -> None:
    """Encode ``message`` and put it with its ``application/json;roomsense/<schema>`` encoding.

    ``target`` is a session (``key`` is used) or a publisher (``key`` is
    ignored: the publisher's own key applies). A session target without
    ``timestamp`` gets a fresh one, so every sample carries its HLC time.
    """
    payload = codec.encode(message, fmt)
    encoding = codec.encoding_for(message, fmt)
    if isinstance(target, zenoh.Publisher):
        target.put(payload, encoding=encoding, timestamp=timestamp)
    else:
        target.put(key, payload, encoding=encoding, timestamp=timestamp or target.new_timestamp())


def sample_format(sample: zenoh.Sample) -> codec.Format:
    """The payload format named by a sample's encoding."""
    return codec.format_of(str(sample.encoding))


def decode_sample(sample: zenoh.Sample, kind: Any) -> Any:
    """Decode a sample's payload as ``kind``; a :class:`DecodeError` names the key and the bad field."""
    try:
        return codec.decode(sample.payload.to_bytes(), kind, sample_format(sample))
    except DecodeError as exc:
        raise DecodeError(f"{sample.key_expr}: {exc}") from exc


# ---------------------------------------------------------------- receiving


class SampleWorker:
    """Hands items from a Zenoh callback to one worker thread, so the callback stays fast.

    Use an instance as the callback (``session.declare_subscriber(key, worker)``).
    The queue is bounded: when the handler falls behind, new items are dropped
    and counted in :attr:`dropped` rather than blocking Zenoh's receive path.
    An exception in the handler is logged and counted in :attr:`errors`; the
    worker goes on with the next item.
    """

    _STOP = object()

    def __init__(self, handler: Callable[[Any], None], *, maxsize: int = 10_000, name: str = "sample-worker") -> None:
        self._handler = handler
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        self._name = name
        self.received = 0
        self.handled = 0
        self.dropped = 0
        self.errors = 0
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def __call__(self, item: Any) -> None:
        if self._closed.is_set():
            return
        self.received += 1
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 1000 == 0:
                log.warning("%s: queue full, %d items dropped so far", self._name, self.dropped)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is self._STOP:
                return
            try:
                self._handler(item)
            except Exception:
                self.errors += 1
                log.exception("%s: handler failed", self._name)
            finally:
                self.handled += 1

    def drain(self, timeout: float = 5.0) -> bool:
        """Wait until every item received so far has been handled or dropped; False on timeout."""
        pause = threading.Event()
        waited = 0.0
        while self.handled + self.dropped < self.received and waited < timeout:
            pause.wait(0.005)
            waited += 0.005
        return self.handled + self.dropped >= self.received

    def close(self, timeout: float = 5.0) -> None:
        """Stop accepting items, let the queued ones finish and join the thread."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._queue.put(self._STOP)
        self._thread.join(timeout)

    def __enter__(self) -> SampleWorker:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _json_default(value: Any) -> Any:
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")


_reply_encoder = msgspec.json.Encoder(enc_hook=_json_default)


def reply_json(query: zenoh.Query, key: str, value: Any) -> None:
    """Reply to ``query`` on ``key`` with ``value`` (a Struct, dict, list…) as JSON, encoding ``application/json``."""
    query.reply(key, _reply_encoder.encode(value), encoding=JSON_ENCODING)


def reply_error(query: zenoh.Query, message: str) -> None:
    """Reply with an error: a JSON object ``{"error": message}``."""
    query.reply_err(_reply_encoder.encode({"error": message}), encoding=JSON_ENCODING)


def parse_selector_params(query: zenoh.Query | zenoh.Selector | str) -> dict[str, str]:
    """The selector's parameters as a dict, Zenoh's own ones (``_time=[now(-1h)..]``) included as given."""
    parameters = zenoh.Parameters(query.partition("?")[2]) if isinstance(query, str) else query.parameters
    return {name: value for name, value in parameters}


# ---------------------------------------------------------------- liveliness and lifetime


def declare_token(session: zenoh.Session, key: str) -> zenoh.LivelinessToken:
    """Declare the agent's liveliness token (``<prefix>/agents/<kind>/<id>``); undeclare it on shutdown."""
    return session.liveliness().declare_token(key)


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[threading.Event]:
    """Within the block, SIGINT and SIGTERM set ``stop``; the previous handlers come back afterwards.

    Signals can only be caught in the main thread; elsewhere this installs nothing.
    """
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def _handler(_signum: int, _frame: Any) -> None:
            # The handler runs in the main thread, which may hold ``stop``'s own lock at this
            # instant (inside Event.wait): setting it here could deadlock, so another thread does.
            threading.Thread(target=stop.set, name="stop-signal", daemon=True).start()

        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, _handler)
    try:
        yield stop
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def run_until_signal(stop: threading.Event, *, poll_s: float = 0.2) -> None:
    """Block until ``stop`` is set; SIGINT and SIGTERM set it."""
    with stop_on_signals(stop):
        while not stop.wait(poll_s):
            continue


class AgentRuntime:
    """One agent's session, liveliness token and stop event, for the time of a ``with`` block.

    >>> with AgentRuntime(deployment, "context", "main") as runtime:
    ...     runtime.session.declare_subscriber(runtime.keys.object_events(), worker)
    ...     runtime.wait()
    """

    def __init__(self, deployment: Deployment, kind: str, agent_id: str, **overrides: Any) -> None:
        self.deployment = deployment
        self.keys: Keys = deployment.keys
        self.kind = kind
        self.agent_id = agent_id
        self.token_key = self.keys.agent(kind, agent_id)
        self.stop = threading.Event()
        self._overrides = overrides
        self._session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise SessionError(f"agent {self.kind}/{self.agent_id} has no open session")
        return self._session

    def __enter__(self) -> AgentRuntime:
        self._session = open_session(self.deployment, **self._overrides)
        try:
            self._token = declare_token(self._session, self.token_key)
        except Exception:
            self._session.close()
            self._session = None
            raise
        return self

    def wait(self) -> None:
        """Run until SIGINT/SIGTERM or until :attr:`stop` is set."""
        run_until_signal(self.stop)

    def __exit__(self, *_exc: object) -> None:
        self.stop.set()
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:
                log.debug("liveliness token %s already gone", self.token_key)
            self._token = None
        if self._session is not None:
            self._session.close()
            self._session = None


@contextmanager
def session_scope(deployment: Deployment | None = None, **overrides: Any) -> Iterator[zenoh.Session]:
    """``open_session`` as a context manager that always closes the session."""
    session = open_session(deployment, **overrides)
    try:
        yield session
    finally:
        session.close()
