"""The bridge: answers KQML addressed to ``context-manager`` from a :class:`ContextProvider`.

Performatives: ``ask-if`` (``tell true`` or ``sorry``), ``ask-one`` (the pattern bound),
``ask-all`` (a list of bound patterns; optional ``:aspect`` template), ``stream-all`` (one
``tell`` per answer, then ``eos``), ``subscribe`` (content is an ask; an immediate answer,
then a ``tell`` with ``:in-reply-to`` the subscribe's ``:reply-with`` whenever the answer
changes, a ``sorry`` when it becomes empty), ``discard`` (ends a subscription), ``tell`` /
``untell`` (passed to the provider, with the :class:`~.provider.Teller` when the provider is
:class:`~.provider.TellerAware`). Changes are coalesced: a burst of changes yields one
update per subscription with the newest answer. Subscriptions asking the same question share
one evaluation and one serialization per change.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from .content import is_ground, match_fact, split_pattern, substitute
from .errors import KqmlError, MalformedMessage, ProviderError
from .message import Performative
from .provider import ContextProvider, Teller, TellerAware
from .syntax import KString, Raw, dumps

__all__ = ["ASK_VERBS", "ContextBridge", "Endpoint"]

log = logging.getLogger(__name__)

ASK_VERBS = frozenset({"ask-if", "ask-one", "ask-all", "stream-all"})
_SILENT_VERBS = frozenset({"reply", "sorry", "error", "eos", "ready", "next", "rest"})


class Endpoint(Protocol):
    """Where replies go: a connection of the facilitator (or a proxy that rewrites replies)."""

    @property
    def name(self) -> str: ...

    @property
    def closed(self) -> bool: ...

    def send_message(self, message: Performative) -> bool: ...

    def send_bytes(self, data: bytes) -> bool: ...


@dataclass(eq=False)
class _Subscription:
    endpoint: Endpoint
    reply_with: Any
    tell_prefix: bytes
    sorry_line: bytes
    group: _Group
    last: Any = None


@dataclass(eq=False)
class _Group:
    verb: str
    pattern: tuple[Any, ...]
    aspect: Any
    predicate: str
    key: tuple[str, str, str]
    members: list[_Subscription] = field(default_factory=list)


def _query_of(message: Performative) -> tuple[str, tuple[Any, ...], Any]:
    content = message.get("content")
    if content is None:
        raise MalformedMessage(f"{message.name} needs a :content pattern")
    split_pattern(content)
    return message.name, content, message.get("aspect")


class ContextBridge:
    """Answers asks, subscriptions and tells for one agent name (``context-manager`` by default)."""

    def __init__(self, provider: ContextProvider, *, name: str = "context-manager", max_subscriptions: int = 10_000):
        self.provider = provider
        self.name = name
        self.max_subscriptions = max_subscriptions
        self._loop: asyncio.AbstractEventLoop | None = None
        self._unwatch: Callable[[], None] | None = None
        self._groups: dict[tuple[str, str, str], _Group] = {}
        self._by_predicate: dict[str, set[tuple[str, str, str]]] = {}
        self._by_endpoint: dict[Endpoint, dict[str, _Subscription]] = {}
        self._dirty: set[str] = set()
        self._flush_task: asyncio.Task[None] | None = None
        self._ids = itertools.count(1)
        self.updates_sent = 0
        self.errors_sent = 0

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Begin watching the provider; call from the event loop that will serve the bridge."""
        self._loop = asyncio.get_running_loop()
        self._unwatch = self.provider.watch(self._changed_from_any_thread)

    async def close(self) -> None:
        if self._unwatch is not None:
            self._unwatch()
            self._unwatch = None
        if self._flush_task is not None:
            self._flush_task.cancel()
            await asyncio.gather(self._flush_task, return_exceptions=True)
            self._flush_task = None

    def predicates(self) -> tuple[str, ...]:
        try:
            return tuple(self.provider.predicates())
        except Exception:
            log.exception("provider failed to list its predicates")
            return ()

    def has_subscriptions(self, endpoint: Endpoint) -> bool:
        return bool(self._by_endpoint.get(endpoint))

    @property
    def subscription_count(self) -> int:
        return sum(len(subs) for subs in self._by_endpoint.values())

    def drop_endpoint(self, endpoint: Endpoint) -> None:
        """Forget every subscription of a closed connection."""
        for subscription in list(self._by_endpoint.pop(endpoint, {}).values()):
            self._remove_member(subscription)

    # ------------------------------------------------------------ replies

    def _reply(self, endpoint: Endpoint, request: Performative, verb: str, content: Any = None) -> Performative:
        reply = Performative(verb)
        reply.set("sender", self.name)
        receiver = request.get("sender")
        reply.set("receiver", receiver if receiver is not None else endpoint.name)
        reply_with = request.get("reply-with")
        if reply_with is not None:
            reply.set("in-reply-to", reply_with)
        if content is not None:
            reply.set("content", content)
        return reply

    def _error(self, endpoint: Endpoint, request: Performative, comment: str) -> None:
        self.errors_sent += 1
        reply = self._reply(endpoint, request, "error")
        reply.set("comment", KString(comment))
        endpoint.send_message(reply)

    # ------------------------------------------------------------ entry point

    async def handle(self, message: Performative, endpoint: Endpoint) -> None:
        """Answer one message; never raises (every failure becomes an ``error`` to the requester)."""
        verb = message.name
        try:
            if verb in ASK_VERBS:
                await self._ask(message, endpoint)
            elif verb == "subscribe":
                await self._subscribe(message, endpoint)
            elif verb == "discard":
                self._discard(message, endpoint)
            elif verb in ("tell", "untell"):
                await self._tell(message, endpoint)
            elif verb in _SILENT_VERBS:
                log.debug("%s ignores %s from %s", self.name, verb, endpoint.name)
            else:
                self._error(endpoint, message, f"{self.name} does not handle {verb}")
        except (MalformedMessage, ProviderError) as exc:
            self._error(endpoint, message, str(exc))
        except KqmlError as exc:
            self._error(endpoint, message, f"cannot answer: {exc}")
        except Exception as exc:  # a provider bug must not take the facilitator down
            log.exception("provider failed on %s", message)
            self._error(endpoint, message, f"provider failed: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------------ asks

    async def evaluate(self, verb: str, pattern: tuple[Any, ...], aspect: Any = None) -> Any:
        """The answer content of an ask, or None when there is none (a ``sorry``)."""
        predicate, args = split_pattern(pattern)
        query = tuple(arg if is_ground(arg) else None for arg in args)
        facts = await self.provider.facts(predicate, query)
        template = pattern if aspect is None else aspect
        answers: list[Any] = []
        seen: set[str] = set()
        first_only = verb in ("ask-if", "ask-one")
        for fact in facts:
            if type(fact) is not tuple:
                fact = tuple(fact)
            bindings = match_fact(args, fact, trust_ground=True)
            if bindings is None:
                continue
            answer = substitute(template, bindings)
            if first_only:
                return "true" if verb == "ask-if" else answer
            text = dumps(answer)
            if text not in seen:
                seen.add(text)
                answers.append(answer)
        if first_only or not answers:
            return None
        return tuple(answers)

    async def _ask(self, message: Performative, endpoint: Endpoint) -> None:
        verb, pattern, aspect = _query_of(message)
        answer = await self.evaluate(verb, pattern, aspect)
        if answer is None:
            if verb == "stream-all":
                endpoint.send_message(self._reply(endpoint, message, "eos"))
            else:
                endpoint.send_message(self._reply(endpoint, message, "sorry"))
            return
        if verb == "stream-all":
            for item in answer:
                endpoint.send_message(self._reply(endpoint, message, "tell", item))
            endpoint.send_message(self._reply(endpoint, message, "eos"))
            return
        endpoint.send_message(self._reply(endpoint, message, "tell", answer))

    # ------------------------------------------------------------ subscriptions

    async def _subscribe(self, message: Performative, endpoint: Endpoint) -> None:
        inner_expr = message.get("content")
        if inner_expr is None:
            raise MalformedMessage("subscribe needs a :content ask, e.g. (ask-one :content (pose ?o ?x ?y ?h))")
        inner = Performative.from_expr(inner_expr)
        if inner.name not in ("ask-if", "ask-one", "ask-all"):
            raise MalformedMessage(f"subscribe content must be ask-if, ask-one or ask-all, not {inner.verb}")
        verb, pattern, aspect = _query_of(inner)
        predicate = pattern[0]
        if message.get("reply-with") is None:
            message.set("reply-with", f"{self.name}-sub-{next(self._ids)}")
        reply_with = message.get("reply-with")
        ident = dumps(reply_with)
        held = self._by_endpoint.get(endpoint, {})
        if ident not in held and len(held) >= self.max_subscriptions:
            raise MalformedMessage(f"too many subscriptions on this connection (limit {self.max_subscriptions})")
        answer = await self.evaluate(verb, pattern, aspect)
        if endpoint.closed:
            return
        key = (verb, dumps(pattern), dumps(aspect))
        group = self._groups.get(key)
        if group is None:
            group = _Group(verb, pattern, aspect, predicate, key)
            self._groups[key] = group
            self._by_predicate.setdefault(predicate, set()).add(key)
        sorry = self._reply(endpoint, message, "sorry")
        head = self._reply(endpoint, message, "tell", Raw("\0"))
        prefix = head.encode().split(b"\0", 1)[0]
        subscription = _Subscription(endpoint, reply_with, prefix, sorry.encode(), group, answer)
        mine = self._by_endpoint.setdefault(endpoint, {})
        old = mine.pop(ident, None)
        if old is not None:
            self._remove_member(old)
        mine[ident] = subscription
        group.members.append(subscription)
        self._send_answer(subscription, None if answer is None else dumps(answer).encode())

    def _send_answer(self, subscription: _Subscription, content: bytes | None) -> None:
        """A ``tell`` of the serialized answer ``content``, or ``sorry`` when there is none."""
        if content is None:
            subscription.endpoint.send_bytes(subscription.sorry_line)
        else:
            subscription.endpoint.send_bytes(subscription.tell_prefix + content + b")\n")

    def _remove_member(self, subscription: _Subscription) -> None:
        group = subscription.group
        if subscription in group.members:
            group.members.remove(subscription)
        if not group.members:
            self._groups.pop(group.key, None)
            keys = self._by_predicate.get(group.predicate)
            if keys is not None:
                keys.discard(group.key)
                if not keys:
                    del self._by_predicate[group.predicate]

    def _discard(self, message: Performative, endpoint: Endpoint) -> None:
        target = message.get("in-reply-to")
        if target is None:
            target = message.get("content")
        if target is None:
            raise MalformedMessage("discard needs :in-reply-to (or :content) naming the subscription's :reply-with")
        mine = self._by_endpoint.get(endpoint, {})
        subscription = mine.pop(dumps(target), None)
        if subscription is None and type(target) is tuple:
            for ident, candidate in list(mine.items()):
                group = candidate.group
                inner = Performative(group.verb, [(":content", group.pattern)])
                if dumps(inner.to_expr()) == dumps(target):
                    subscription = mine.pop(ident)
                    break
        if subscription is None:
            raise MalformedMessage(f"no subscription {dumps(target)[:80]} on this connection")
        self._remove_member(subscription)
        if message.get("reply-with") is not None:
            endpoint.send_message(self._reply(endpoint, message, "reply", "discarded"))

    def _changed_from_any_thread(self, predicates: frozenset[str]) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self._mark_dirty, predicates)
        except RuntimeError:  # the loop closed meanwhile
            return

    def _mark_dirty(self, predicates: frozenset[str]) -> None:
        self._dirty.update(p for p in predicates if p in self._by_predicate)
        if self._dirty and self._flush_task is None:
            self._flush_task = asyncio.get_running_loop().create_task(self._flush())

    async def _flush(self) -> None:
        try:
            while self._dirty:
                dirty, self._dirty = self._dirty, set()
                for predicate in dirty:
                    for key in list(self._by_predicate.get(predicate, ())):
                        group = self._groups.get(key)
                        if group is not None:
                            await self._refresh(group)
        finally:
            self._flush_task = None

    async def _refresh(self, group: _Group) -> None:
        try:
            answer = await self.evaluate(group.verb, group.pattern, group.aspect)
        except Exception:
            log.exception("re-evaluating %s %s failed", group.verb, dumps(group.pattern))
            return
        content: bytes | None = None
        for subscription in list(group.members):
            if subscription.last == answer and type(subscription.last) is type(answer):
                continue
            subscription.last = answer
            if content is None and answer is not None:
                content = dumps(answer).encode()
            self._send_answer(subscription, content)
            self.updates_sent += 1

    # ------------------------------------------------------------ tell / untell

    async def _tell(self, message: Performative, endpoint: Endpoint) -> None:
        fact = message.get("content")
        if type(fact) is not tuple or not fact or type(fact[0]) is not str or fact[0].startswith(("?", ":")):
            raise MalformedMessage(f"{message.name} needs a :content fact (predicate arg ...)")
        if not is_ground(fact):
            raise MalformedMessage(f"a {message.name} fact must be ground, without ?variables: {dumps(fact)[:80]}")
        sender = message.get("sender")
        sender_name = str(sender) if isinstance(sender, str) else endpoint.name
        provider = self.provider
        if isinstance(provider, TellerAware):
            teller = _teller(sender_name, endpoint)
            if message.name == "tell":
                await provider.tell_by(fact, teller=teller)
            else:
                await provider.untell_by(fact, teller=teller)
        elif message.name == "tell":
            await provider.tell(fact, sender=sender_name)
        else:
            await provider.untell(fact, sender=sender_name)
        if message.get("reply-with") is not None:
            endpoint.send_message(self._reply(endpoint, message, "reply", "done"))


def _teller(name: str, endpoint: Endpoint) -> Teller:
    """The teller of a message from ``endpoint``: registered when the connection itself holds ``name``.

    A relayed message (``broker-one``) comes through an endpoint that holds no names: its teller
    is not registered.
    """
    registered = getattr(endpoint, "registered", None)
    key = name.lower()
    if not isinstance(registered, set) or key not in registered:
        return Teller(name)

    def holds() -> bool:
        return not endpoint.closed and key in registered

    return Teller(name, registered=True, holds=holds)
