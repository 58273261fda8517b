"""The facilitator: names, routing and matchmaking between the agents connected to the server.

* ``register`` / ``unregister`` bind a name to a connection (pykqml sends a bare
  ``(register :name X)``); later messages from that connection get ``:sender X`` when they lack it.
* A message with ``:receiver R`` goes to the connection registered as ``R``; one addressed to the
  bridge's name (``context-manager``) or without ``:receiver`` goes to the bridge.
* ``forward`` delivers its ``:content`` message to ``:to``; ``broadcast`` to every other agent.
* ``advertise`` records what an agent answers (``(advertise :content (ask-one :content (pose ...)))``);
  ``recommend-one`` / ``recommend-all`` name such agents, ``recruit-one`` hands the inner message to
  one (it answers the requester directly), ``broker-one`` asks it on the requester's behalf and
  relays the answer with ``:sender facilitator``; ``recruit-all`` / ``broker-all`` do the same with
  every such agent. The bridge counts as having advertised every predicate its provider serves.
* TRIPS's conventions: ``(subscribe :content PATTERN)`` with a TRIPS pattern (see :mod:`.patterns`)
  gets a copy of every matching message other agents send, with or without ``:receiver``, as they
  wrote it; ``(register :name X :group G)`` puts X in group G (``:sender G`` in a pattern and
  ``:receiver G`` then mean its members); ``request`` / ``tell`` to the facilitator
  (``start-module``, ``module-status``, ``define-group``, ``get-status`` ...) are answered or
  acknowledged as TRIPS's Facilitator does, never with an error.
* Routing is verbatim: a message passed on keeps its sender's bytes; only the envelope keywords
  the facilitator sets (``:sender``, ``:receiver``, ``:reply-with``, ``:in-reply-to``) change.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from .bridge import ASK_VERBS, ContextBridge
from .errors import KqmlSyntaxError, MalformedMessage
from .message import Performative
from .patterns import PatternIndex, compile_pattern, is_pattern
from .syntax import KString, dumps, loads

__all__ = ["Facilitator", "Peer"]

log = logging.getLogger(__name__)

_ATOM_KEYWORDS = (":sender", ":receiver", ":reply-with", ":in-reply-to")
_QUIET_VERBS = frozenset({"reply", "sorry", "error", "eos", "ready", "next", "rest"})
_MAX_PATTERNS = 10_000
_BRIDGE_VERBS = ASK_VERBS | {"subscribe", "tell", "untell", "discard"}
_MAX_PENDING = 10_000
# requests TRIPS modules and launchers send the facilitator; acknowledged, none is an error
_TRIPS_REQUESTS = frozenset(
    {
        "start-module",
        "stop-module",
        "exit",
        "chdir",
        "hide-window",
        "show-window",
        "start-conversation",
        "end-conversation",
        "ready",
        "module-status",
    }
)
_STATUS_TELLS = frozenset({"module-status", "component-status", "start-conversation", "end-conversation"})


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


class _QuietEndpoint:
    """Passes the bridge's answers to a selective broadcast on, but not its error or sorry (TRIPS sends none)."""

    def __init__(self, peer: Peer) -> None:
        self._peer = peer

    @property
    def name(self) -> str:
        return self._peer.name

    @property
    def closed(self) -> bool:
        return self._peer.closed

    def send_message(self, message: Performative) -> bool:
        if message.name in ("error", "sorry"):
            return True
        return self._peer.send_message(message)

    def send_bytes(self, data: bytes) -> bool:
        return self._peer.send_bytes(data)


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
        self._groups: dict[str, set[str]] = {}
        self._group_parents: dict[str, str] = {}
        self._watchers: PatternIndex[Peer] = PatternIndex()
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
        if key in self._groups:
            return f"name {name} is a group (register :name <you> :group {name} joins it)"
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
        for members in self._groups.values():
            members.discard(key)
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
        self._watchers.remove(peer)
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
        copies = self._publish(message, peer)
        handler = self._HANDLERS.get(verb)
        try:
            if self._for_facilitator(message) and verb == "subscribe" and is_pattern(message.get("content"), ASK_VERBS):
                self._subscribe_pattern(message, peer)
            elif handler is not None and self._for_facilitator(message):
                await handler(self, message, peer, copies)
            else:
                await self._route(message, peer, copies)
        except MalformedMessage as exc:
            self.error(peer, message, str(exc))

    # ------------------------------------------------------------ TRIPS: groups and pattern subscriptions

    def _in_group(self, group: str, name: str) -> bool:
        """Whether agent ``name`` is in ``group`` or in a group defined under it."""
        return _key(group) in self._groups and _key(group) in self._groups_of(name)

    def _groups_of(self, name: str) -> list[str]:
        """Every group ``name`` is in, directly or through a group defined under another."""
        if not self._groups:
            return []
        name_key = _key(name)
        found: list[str] = []
        for key, members in self._groups.items():
            if name_key in members:
                at: str | None = key
                while at is not None and at not in found:
                    found.append(at)
                    at = self._group_parents.get(at)
        return found

    def _group_members(self, group: str) -> list[Peer]:
        members: dict[int, Peer] = {}
        for name in self.registered_names():
            if self._in_group(group, name):
                peer = self.lookup(name)
                if peer is not None:
                    members[id(peer)] = peer
        return list(members.values())

    def _join_groups(self, message: Performative, peer: Peer, name: str) -> None:
        groups = message.get("group")
        if groups is None:
            return
        if isinstance(groups, KString) and groups.strip().startswith("("):
            try:
                groups = loads(groups)  # pykqml sends a list of groups as a string: :group "(a b)"
            except KqmlSyntaxError as exc:
                raise MalformedMessage(f":group {dumps(groups)[:60]} is not a list of group names: {exc}") from None
        names = groups if type(groups) is tuple else (groups,)
        for group in names:
            if not _is_atom(group) or not str(group):
                self.error(peer, message, f":group must be a group name or a list of them, not {dumps(group)[:60]}")
                continue
            key = _key(group)
            if key in self._names or key in (_key(self.name), _key(self.bridge_name)):
                self.error(peer, message, f"{group} is an agent, not a group: {name} was not put in it")
                continue
            self._groups.setdefault(key, set()).add(_key(name))

    def _publish(self, message: Performative, peer: Peer) -> int:
        """Copy a message to every pattern subscriber it matches but its sender and receiver; how many got it."""
        watchers = self._watchers
        if not len(watchers):
            return 0
        found = watchers.matching(
            message.to_expr,
            verb=message.name,
            content=message.get("content"),
            sender=message.get("sender"),
            sender_groups=self._groups_of,
            in_group=self._in_group,
        )
        if not found:
            return 0
        receiver = message.get("receiver")
        target = self.lookup(receiver) if receiver is not None else None
        data: bytes | None = None
        count = 0
        for who in found:
            if who is peer or who is target or who.closed:
                continue
            if data is None:
                data = message.encode()
            if who.send_bytes(data):
                count += 1
        self.routed += count
        return count

    def _subscribe_pattern(self, message: Performative, peer: Peer) -> None:
        spec = message.get("content")
        if len(self._watchers) >= _MAX_PATTERNS:
            self.error(peer, message, f"subscription limit of {_MAX_PATTERNS} patterns reached; unsubscribe some first")
            return
        self._watchers.add(compile_pattern(spec), peer)
        self._ack(peer, message, "subscribed")

    async def _unsubscribe(self, message: Performative, peer: Peer, copies: int) -> None:
        spec = message.get("content")
        if spec is None:
            raise MalformedMessage("unsubscribe needs :content PATTERN, the pattern it subscribed with")
        removed = self._watchers.remove(peer, spec)
        if not removed:
            self.error(peer, message, f"no subscription to {dumps(spec)[:80]} from {peer.name}")
            return
        self._ack(peer, message, "unsubscribed")

    def watches(self, peer: Peer) -> bool:
        """Whether a connection holds a pattern subscription (it may then stay quiet, as a subscriber)."""
        return self._watchers.holds(peer)

    def subscriptions(self) -> list[tuple[str, str]]:
        """(subscriber, pattern) of every pattern subscription, for status displays."""
        return [(who.name, dumps(pattern.spec)) for pattern, who in self._watchers.entries()]

    async def _request(self, message: Performative, peer: Peer, copies: int) -> None:
        content = message.get("content")
        addressed = message.get("receiver") is not None
        if type(content) is not tuple or not content or type(content[0]) is not str:
            if addressed:
                raise MalformedMessage("request needs :content (action ...), e.g. (start-module :name m)")
            return
        action = content[0].lower()
        if action == "define-group":
            self._define_group(message, peer, content)
        elif action == "get-status":
            status = tuple((name, *value) for name, value in sorted(self.status.items()))
            peer.send_message(self._reply(peer, message, "tell", status))
        elif action == "dump-registry":
            groups = tuple((group, *sorted(members)) for group, members in sorted(self._groups.items()))
            self._ack(peer, message, (tuple(self.registered_names()), groups))
        elif action == "dump-subscriptions":
            self._ack(peer, message, tuple((who, KString(spec)) for who, spec in self.subscriptions()))
        elif action in _TRIPS_REQUESTS:
            log.info("%s asked the facilitator to %s: acknowledged", peer.name, dumps(content)[:120])
            self._ack(peer, message, "ok")
        elif addressed:
            known = ", ".join(sorted(_TRIPS_REQUESTS | {"define-group", "get-status", "dump-registry"}))
            self.error(peer, message, f"{self.name} does not handle request {content[0]}; it handles {known}")
        elif not copies:
            log.debug("request %s from %s reached no subscriber", content[0], peer.name)

    def _define_group(self, message: Performative, peer: Peer, content: tuple[Any, ...]) -> None:
        if len(content) < 2 or not _is_atom(content[1]):
            raise MalformedMessage("define-group needs a name: (define-group G :parent P)")
        group = _key(content[1])
        if group in self._names:
            self.error(peer, message, f"{content[1]} is an agent's name, not a group")
            return
        parent = Performative.from_expr(("define-group", *content[2:])).get("parent") if len(content) > 2 else None
        if parent is not None:
            if _key(parent) not in self._groups:
                self.error(peer, message, f"unknown parent for define-group: {parent}; define it first")
                return
            self._group_parents[group] = _key(parent)
        self._groups.setdefault(group, set())
        self._ack(peer, message, "defined")

    def _for_facilitator(self, message: Performative) -> bool:
        receiver = message.get("receiver")
        return receiver is None or _key(receiver) == _key(self.name)

    async def _route(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        receiver = message.get("receiver")
        verb = message.name
        bridge = self.bridge
        if receiver is None or _key(receiver) == _key(self.bridge_name):
            if verb == "tell" and receiver is None and self._is_status(message):
                return
            broadcast = receiver is None and copies > 0
            if broadcast and (verb not in _BRIDGE_VERBS or not self._bridge_serves(message)):
                return  # a selective broadcast that reached its subscribers, as in TRIPS
            if bridge is None:
                if verb not in _QUIET_VERBS and not broadcast:
                    self.error(peer, message, "no context-manager is attached to this facilitator")
                return
            await bridge.handle(message, _QuietEndpoint(peer) if broadcast else peer)
            return
        if _key(receiver) == _key(self.name):
            if self._relay_broker_answer(message):
                return
            if verb == "tell" and self._is_status(message):
                return
            if verb not in _QUIET_VERBS:
                self.error(peer, message, f"{self.name} does not handle {message.verb}")
            return
        target = self.lookup(receiver)
        if target is None:
            if _key(receiver) in self._groups:
                members = [p for p in self._group_members(str(receiver)) if p is not peer]
                data = message.encode()
                self.routed += sum(1 for member in members if member.send_bytes(data))
                return
            if verb not in _QUIET_VERBS:
                self.error(peer, message, f"unknown receiver {receiver}")
            return
        self.routed += 1
        target.send_message(message)

    def _bridge_serves(self, message: Performative) -> bool:
        """Whether the context-manager serves what a tell or untell is about (asks always go to it)."""
        if message.name not in ("tell", "untell") or self.bridge is None:
            return True
        content = message.get("content")
        head = content[0] if type(content) is tuple and content else None
        return type(head) is str and head in self.bridge.predicates()

    def _is_status(self, message: Performative) -> bool:
        """TRIPS's status tells (module-status, component-status ...): recorded, never answered."""
        content = message.get("content")
        if type(content) is tuple and content and type(content[0]) is str and content[0].lower() in _STATUS_TELLS:
            if content[0].lower() == "module-status":
                self.status[message.gets("sender") or ""] = content[1:]
            return True
        return False

    # ------------------------------------------------------------ facilitator verbs

    async def _register(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        name = message.get("name", message.get("sender"))
        if not _is_atom(name) or not str(name):
            raise MalformedMessage("register needs :name <symbol>")
        problem = self._bind(str(name), peer)
        if problem is not None:
            self.error(peer, message, problem)
            return
        self._join_groups(message, peer, str(name))
        self._ack(peer, message, "registered")

    async def _unregister(self, message: Performative, peer: Peer, copies: int = 0) -> None:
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

    async def _advertise(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        if not peer.registered:
            raise MalformedMessage("advertise needs a registered agent: send (register :name <you>) first")
        verb, predicate = self._advertised(message)
        self._adverts.setdefault(_key(peer.name), set()).add((verb, predicate))
        self._ack(peer, message, "advertised")

    async def _unadvertise(self, message: Performative, peer: Peer, copies: int = 0) -> None:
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

    async def _recommend_one(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        found = self._candidates(message)
        peer.send_message(
            self._reply(peer, message, "tell", found[0]) if found else self._reply(peer, message, "sorry")
        )

    async def _recommend_all(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        found = self._candidates(message)
        answer = self._reply(peer, message, "tell", tuple(found)) if found else self._reply(peer, message, "sorry")
        peer.send_message(answer)

    def _inner(self, message: Performative) -> Performative:
        content = message.get("content")
        if content is None:
            raise MalformedMessage(f"{message.name} needs :content <message>")
        return message.inner("content")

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

    async def _recruit_one(self, message: Performative, peer: Peer, copies: int = 0) -> None:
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

    async def _broker_one(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        inner = self._inner(message)
        if inner.name == "subscribe":
            raise MalformedMessage("broker-one cannot carry a subscribe: recruit-one hands it over instead")
        found = self._candidates(message, exclude=peer)
        if not found:
            peer.send_message(self._reply(peer, message, "sorry"))
            return
        await self._broker_to(message, inner, found[0], peer)

    async def _broker_to(self, message: Performative, inner: Performative, to: str, peer: Peer) -> None:
        reply_with = message.get("reply-with", inner.get("reply-with"))
        bridge = self.bridge
        if bridge is not None and to == bridge.name:
            inner.set("sender", peer.name)
            await bridge.handle(inner, _RelayEndpoint(peer, self.name, reply_with))
            return
        ident = f"{self.name}-{next(self._ids)}"
        if len(self._pending) >= _MAX_PENDING:  # answers that never came: forget the oldest
            del self._pending[next(iter(self._pending))]
        self._pending[ident.lower()] = _Pending(peer, reply_with, inner.name)
        inner.set("sender", self.name)
        inner.set("receiver", to)
        inner.set("reply-with", ident)
        await self._deliver(inner, to, peer, message)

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

    async def _forward(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        inner = self._inner(message)
        to = message.get("to", inner.get("receiver"))
        if not _is_atom(to):
            raise MalformedMessage("forward needs :to <agent> (or a :receiver in the inner message)")
        inner.set("receiver", to)
        if inner.get("sender") is None:
            inner.set("sender", message.get("from", peer.name))
        if await self._deliver(inner, str(to), peer, message):
            self._ack(peer, message, "forwarded")

    async def _broadcast(self, message: Performative, peer: Peer, copies: int = 0) -> None:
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

    async def _recruit_all(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        """Hand the inner message to every agent that advertised it; each answers the requester itself."""
        found = self._candidates(message, exclude=peer)
        if not found:
            peer.send_message(self._reply(peer, message, "sorry"))
            return
        for name in found:
            inner = self._inner(message)
            inner.set("sender", peer.name)
            inner.set("receiver", name)
            if inner.get("reply-with") is None and message.get("reply-with") is not None:
                inner.set("reply-with", message.get("reply-with"))
            await self._deliver(inner, name, peer, message)

    async def _broker_all(self, message: Performative, peer: Peer, copies: int = 0) -> None:
        """Ask every agent that advertised the inner message; relay each answer as it comes, as broker-one does."""
        if self._inner(message).name == "subscribe":
            raise MalformedMessage("broker-all cannot carry a subscribe: recruit-all hands it over instead")
        found = self._candidates(message, exclude=peer)
        if not found:
            peer.send_message(self._reply(peer, message, "sorry"))
            return
        for name in found:
            await self._broker_to(message, self._inner(message), name, peer)

    _HANDLERS: ClassVar[dict[str, Callable[[Facilitator, Performative, Peer, int], Any]]] = {
        "register": _register,
        "unregister": _unregister,
        "advertise": _advertise,
        "unadvertise": _unadvertise,
        "recommend-one": _recommend_one,
        "recommend-all": _recommend_all,
        "recruit-one": _recruit_one,
        "broker-one": _broker_one,
        "recruit-all": _recruit_all,
        "broker-all": _broker_all,
        "forward": _forward,
        "broadcast": _broadcast,
        "request": _request,
        "unsubscribe": _unsubscribe,
    }
