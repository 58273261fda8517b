"""The facilitator: names, routing and matchmaking between the agents connected to the server.

* ``register`` / ``unregister`` bind a name to a connection (pykqml sends a bare
  ``(register :name X)``); later messages from that connection get ``:sender X`` when they lack it.
* A message with ``:receiver R`` goes to the connection registered as ``R``; one addressed to the
  bridge's name (``context-manager``) or without ``:receiver`` goes to the bridge.
* ``forward`` delivers its ``:content`` message to ``:to``; ``broadcast`` to every other agent.
* ``advertise`` records what an agent answers (``(advertise :content (ask-one :content (pose ...)))``);
  ``recommend-one`` / ``recommend-all`` name such agents, ``recruit-one`` hands the inner message to
  one (it answers the requester directly), ``broker-one`` asks it on the requester's behalf and
  relays the answer with ``:sender facilitator``. The bridge counts as having advertised every
  predicate its provider serves.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from .bridge import ASK_VERBS, ContextBridge
from .errors import MalformedMessage
from .message import Performative
from .syntax import KString, dumps

__all__ = ["Facilitator", "Peer"]

log = logging.getLogger(__name__)

_ATOM_KEYWORDS = (":sender", ":receiver", ":reply-with", ":in-reply-to")
_QUIET_VERBS = frozenset({"reply", "sorry", "error", "eos", "ready", "next", "rest"})
_BRIDGE_VERBS = ASK_VERBS | {"subscribe", "tell", "untell", "discard"}
_MAX_PENDING = 10_000


class Peer(Protocol):
    """A facilitator connection as the facilitator sees it (see :class:`~roomsense.kqml.server.Connection`)."""

    name: str
    registered: set[str]

    @property
    def closed(self) -> bool: ...

    def send_message(self, message: Performative) -> bool: ...

    def send_bytes(self, data: bytes) -> bool: ...


@dataclass
class _Pending:
    requester: Peer
    reply_with: Any
    inner_verb: str


class _RelayEndpoint:
    """Passes the bridge's replies to a requester under the facilitator's name (for ``broker-one``)."""

    def __init__(self, peer: Peer, facilitator_name: str, reply_with: Any) -> None:
        self._peer = peer
        self._facilitator_name = facilitator_name
        self._reply_with = reply_with

    @property
    def name(self) -> str:
        return self._peer.name

    @property
    def closed(self) -> bool:
        return self._peer.closed

    def send_message(self, message: Performative) -> bool:
        message.set("sender", self._facilitator_name)
        if self._reply_with is not None:
            message.set("in-reply-to", self._reply_with)
        return self._peer.send_message(message)

    def send_bytes(self, data: bytes) -> bool:
        return self._peer.send_bytes(data)


def _is_atom(value: Any) -> bool:
    return isinstance(value, str | int) and not isinstance(value, bool)


def _key(name: Any) -> str:
    return str(name).lower()


class Facilitator:
    """Routing state of one server. All methods run on the server's event loop."""

    def __init__(
        self, bridge: ContextBridge | None, *, name: str = "facilitator", bridge_name: str = "context-manager"
    ) -> None:
        self.name = name
        self.bridge = bridge
        self.bridge_name = bridge.name if bridge is not None else bridge_name
        self._names: dict[str, Peer] = {}
        self._adverts: dict[str, set[tuple[str, str]]] = {}
        self._pending: dict[str, _Pending] = {}
        self._ids = itertools.count(1)
        self.status: dict[str, Any] = {}
        self.routed = 0
        self.errors_sent = 0

    # ------------------------------------------------------------ names

    def lookup(self, name: Any) -> Peer | None:
        peer = self._names.get(_key(name))
        if peer is not None and peer.closed:
            self._unbind(_key(name))
            return None
        return peer

    def registered_names(self) -> list[str]:
        return sorted(self._names)

    def _bind(self, name: str, peer: Peer) -> str | None:
        key = _key(name)
        if key in (_key(self.bridge_name), _key(self.name)):
            return f"name {name} is reserved"
        holder = self.lookup(key)
        if holder is not None and holder is not peer:
            return f"name {name} is already registered by another connection"
        self._names[key] = peer
        peer.registered.add(key)
        if not peer.name or peer.name.startswith("anonymous-"):
            peer.name = str(name)
        return None

    def _unbind(self, key: str) -> None:
        peer = self._names.pop(key, None)
        self._adverts.pop(key, None)
        if peer is not None:
            peer.registered.discard(key)

    def attached(self, peer: Peer) -> None:
        """A new connection: reachable under its provisional name until it registers."""
        self._names[_key(peer.name)] = peer

    def disconnected(self, peer: Peer) -> None:
        for key in [k for k, p in self._names.items() if p is peer]:
            self._unbind(key)
        for ident, pending in list(self._pending.items()):
            if pending.requester is peer:
                del self._pending[ident]
        if self.bridge is not None:
            self.bridge.drop_endpoint(peer)

    # ------------------------------------------------------------ replies

    def _reply(self, peer: Peer, request: Performative, verb: str, content: Any = None) -> Performative:
        reply = Performative(verb)
        reply.set("sender", self.name)
        reply.set("receiver", peer.name)
        reply_with = request.get("reply-with")
        if reply_with is not None:
            reply.set("in-reply-to", reply_with)
        if content is not None:
            reply.set("content", content)
        return reply

    def error(self, peer: Peer, request: Performative | None, comment: str) -> None:
        self.errors_sent += 1
        if request is None:
            reply = Performative("error", [(":sender", self.name), (":receiver", peer.name)])
        else:
            reply = self._reply(peer, request, "error")
        reply.set("comment", KString(comment))
        peer.send_message(reply)

    def _ack(self, peer: Peer, request: Performative, content: Any = "ok") -> None:
        if request.get("reply-with") is not None:
            peer.send_message(self._reply(peer, request, "reply", content))

    # ------------------------------------------------------------ dispatch

    async def dispatch(self, message: Performative, peer: Peer) -> None:
        for keyword in _ATOM_KEYWORDS:
            value = message.get(keyword)
            if value is not None and not _is_atom(value):
                self.error(peer, None, f"{keyword} must be a symbol, string or number, not {dumps(value)[:60]}")
                return
        sender = message.get("sender")
        if not peer.registered and isinstance(sender, str) and self.lookup(sender) is None:
            self._bind(sender, peer)
        if sender is None or self.lookup(sender) is not peer:
            message.set("sender", peer.name)
        verb = message.name
        handler = self._HANDLERS.get(verb)
        try:
            if handler is not None and self._for_facilitator(message):
                await handler(self, message, peer)
            else:
                await self._route(message, peer)
        except MalformedMessage as exc:
            self.error(peer, message, str(exc))

    def _for_facilitator(self, message: Performative) -> bool:
        receiver = message.get("receiver")
        return receiver is None or _key(receiver) == _key(self.name)

    async def _route(self, message: Performative, peer: Peer) -> None:
        receiver = message.get("receiver")
        verb = message.name
        bridge = self.bridge
        if receiver is None or _key(receiver) == _key(self.bridge_name):
            if verb == "tell" and receiver is None and self._is_status(message):
                return
            if bridge is None:
                if verb not in _QUIET_VERBS:
                    self.error(peer, message, "no context-manager is attached to this facilitator")
                return
            await bridge.handle(message, peer)
            return
        if _key(receiver) == _key(self.name):
            if self._relay_broker_answer(message):
                return
            if verb not in _QUIET_VERBS:
                self.error(peer, message, f"{self.name} does not handle {message.verb}")
            return
        target = self.lookup(receiver)
        if target is None:
            if verb not in _QUIET_VERBS:
                self.error(peer, message, f"unknown receiver {receiver}")
            return
        self.routed += 1
        target.send_message(message)

    def _is_status(self, message: Performative) -> bool:
        content = message.get("content")
        if type(content) is tuple and content and content[0] == "module-status":
            self.status[message.gets("sender") or ""] = content[1:]
            return True
        return False

    # ------------------------------------------------------------ facilitator verbs

    async def _register(self, message: Performative, peer: Peer) -> None:
        name = message.get("name", message.get("sender"))
        if not _is_atom(name) or not str(name):
            raise MalformedMessage("register needs :name <symbol>")
        problem = self._bind(str(name), peer)
        if problem is not None:
            self.error(peer, message, problem)
            return
        self._ack(peer, message, "registered")

    async def _unregister(self, message: Performative, peer: Peer) -> None:
        name = message.get("name", peer.name)
        key = _key(name)
        if key in peer.registered:
            self._unbind(key)
        self._ack(peer, message, "unregistered")

    def _advertised(self, message: Performative) -> tuple[str, str]:
        content = message.get("content")
        if type(content) is not tuple or not content or type(content[0]) is not str:
            raise MalformedMessage(f"{message.name} needs :content (ask-one :content (predicate ...))")
        if len(content) > 1 and type(content[1]) is str and content[1].startswith(":"):
            inner = Performative.from_expr(content)
            pattern = inner.get("content")
            if type(pattern) is not tuple or not pattern or type(pattern[0]) is not str:
                raise MalformedMessage(f"{message.name} needs a predicate pattern inside {inner.verb}")
            return inner.name, pattern[0]
        return "*", content[0]

    async def _advertise(self, message: Performative, peer: Peer) -> None:
        if not peer.registered:
            raise MalformedMessage("advertise needs a registered agent: send (register :name <you>) first")
        verb, predicate = self._advertised(message)
        self._adverts.setdefault(_key(peer.name), set()).add((verb, predicate))
        self._ack(peer, message, "advertised")

    async def _unadvertise(self, message: Performative, peer: Peer) -> None:
        verb, predicate = self._advertised(message)
        self._adverts.get(_key(peer.name), set()).discard((verb, predicate))
        self._ack(peer, message, "unadvertised")

    def _candidates(self, message: Performative, exclude: Peer | None = None) -> list[str]:
        verb, predicate = self._advertised(message)
        found: list[str] = []
        bridge = self.bridge
        if bridge is not None and predicate in bridge.predicates() and (verb in _BRIDGE_VERBS or verb == "*"):
            found.append(bridge.name)
        for key, adverts in self._adverts.items():
            peer = self.lookup(key)
            if peer is None or peer is exclude:
                continue
            if any(p == predicate and (v == verb or "*" in (v, verb)) for v, p in adverts):
                found.append(peer.name)
        return found

    async def _recommend_one(self, message: Performative, peer: Peer) -> None:
        found = self._candidates(message)
        peer.send_message(
            self._reply(peer, message, "tell", found[0]) if found else self._reply(peer, message, "sorry")
        )

    async def _recommend_all(self, message: Performative, peer: Peer) -> None:
        found = self._candidates(message)
        answer = self._reply(peer, message, "tell", tuple(found)) if found else self._reply(peer, message, "sorry")
        peer.send_message(answer)

    def _inner(self, message: Performative) -> Performative:
        content = message.get("content")
        if content is None:
            raise MalformedMessage(f"{message.name} needs :content <message>")
        return Performative.from_expr(content)

    async def _deliver(self, inner: Performative, to: str, peer: Peer, request: Performative) -> bool:
        bridge = self.bridge
        if bridge is not None and _key(to) == _key(bridge.name):
            await bridge.handle(inner, peer)
            return True
        target = self.lookup(to)
        if target is None:
            self.error(peer, request, f"unknown receiver {to}")
            return False
        self.routed += 1
        return target.send_message(inner)

    async def _recruit_one(self, message: Performative, peer: Peer) -> None:
        inner = self._inner(message)
        found = self._candidates(message, exclude=peer)
        if not found:
            peer.send_message(self._reply(peer, message, "sorry"))
            return
        inner.set("sender", peer.name)
        inner.set("receiver", found[0])
        if inner.get("reply-with") is None and message.get("reply-with") is not None:
            inner.set("reply-with", message.get("reply-with"))
        await self._deliver(inner, found[0], peer, message)

    async def _broker_one(self, message: Performative, peer: Peer) -> None:
        inner = self._inner(message)
        if inner.name == "subscribe":
            raise MalformedMessage("broker-one cannot carry a subscribe: recruit-one hands it over instead")
        found = self._candidates(message, exclude=peer)
        if not found:
            peer.send_message(self._reply(peer, message, "sorry"))
            return
        reply_with = message.get("reply-with", inner.get("reply-with"))
        bridge = self.bridge
        if bridge is not None and found[0] == bridge.name:
            inner.set("sender", peer.name)
            await bridge.handle(inner, _RelayEndpoint(peer, self.name, reply_with))
            return
        ident = f"{self.name}-{next(self._ids)}"
        if len(self._pending) >= _MAX_PENDING:  # answers that never came: forget the oldest
            del self._pending[next(iter(self._pending))]
        self._pending[ident.lower()] = _Pending(peer, reply_with, inner.name)
        inner.set("sender", self.name)
        inner.set("receiver", found[0])
        inner.set("reply-with", ident)
        await self._deliver(inner, found[0], peer, message)

    def _relay_broker_answer(self, message: Performative) -> bool:
        in_reply_to = message.get("in-reply-to")
        if in_reply_to is None:
            return False
        ident = _key(in_reply_to)
        pending = self._pending.get(ident)
        if pending is None:
            return False
        if not (message.name == "tell" and pending.inner_verb in ("stream-all", "subscribe")):
            del self._pending[ident]
        if pending.requester.closed:
            return True
        message.set("sender", self.name)
        message.set("receiver", pending.requester.name)
        if pending.reply_with is None:
            message.remove("in-reply-to")
        else:
            message.set("in-reply-to", pending.reply_with)
        pending.requester.send_message(message)
        return True

    async def _forward(self, message: Performative, peer: Peer) -> None:
        inner = self._inner(message)
        to = message.get("to", inner.get("receiver"))
        if not _is_atom(to):
            raise MalformedMessage("forward needs :to <agent> (or a :receiver in the inner message)")
        inner.set("receiver", to)
        if inner.get("sender") is None:
            inner.set("sender", message.get("from", peer.name))
        if await self._deliver(inner, str(to), peer, message):
            self._ack(peer, message, "forwarded")

    async def _broadcast(self, message: Performative, peer: Peer) -> None:
        inner = self._inner(message)
        if inner.get("sender") is None:
            inner.set("sender", peer.name)
        data = inner.encode()
        count = 0
        for target in {id(p): p for p in self._names.values()}.values():
            if target is not peer and target.registered and not target.closed and target.send_bytes(data):
                count += 1
        self.routed += count
        self._ack(peer, message, count)

    _HANDLERS: ClassVar[dict[str, Callable[[Facilitator, Performative, Peer], Any]]] = {
        "register": _register,
        "unregister": _unregister,
        "advertise": _advertise,
        "unadvertise": _unadvertise,
        "recommend-one": _recommend_one,
        "recommend-all": _recommend_all,
        "recruit-one": _recruit_one,
        "broker-one": _broker_one,
        "forward": _forward,
        "broadcast": _broadcast,
    }
