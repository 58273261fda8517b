"""What an object agent asks of the bus when it changes rooms: is the old room's context letting it go, is the new
room's token free."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from roomsense.protocol import codec
from roomsense.protocol.errors import DecodeError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ObjectLeftRoom

log = logging.getLogger(__name__)

LOOKUP_S = 1.0
"""How long a liveliness look-up waits for its answers."""


def holders_of(session: zenoh.Session, token_key: str) -> list[str]:
    """One entry per live token ``token_key`` (liveliness answers name no holder: the entries are their keys)."""
    return [str(reply.ok.key_expr) for reply in session.liveliness().get(token_key, timeout=LOOKUP_S) if reply.ok]


def await_release(session: zenoh.Session, keys: Keys, object_id: str, leave: Callable[[], Any], wait_s: float) -> str:
    """Call ``leave()`` (it says ``ObjectLeaving``) and wait up to ``wait_s`` for the room's ``ObjectLeftRoom``.

    Returns how the room let go, for the log: its context said so, the room has no context agent,
    or its context did not say so in time (the agent goes on: the object is in the other room).
    """
    if not holders_of(session, keys.agent("context", "*")):
        leave()
        return f"no context agent in {keys.prefix}"
    released = threading.Event()

    def on_event(sample: zenoh.Sample) -> None:
        try:
            event = codec.decode(bytes(sample.payload), ObjectLeftRoom, codec.format_of(str(sample.encoding)))
        except (DecodeError, ValueError):
            return  # another context event
        if event.object == object_id:
            released.set()

    subscriber = session.declare_subscriber(keys.context_events(), on_event)
    try:
        leave()
        if released.wait(wait_s):
            return f"the context of {keys.prefix} let it go"
        log.warning(
            "%s: the context of %s did not say object-left-room within %g s; going on in the new room",
            object_id,
            keys.prefix,
            wait_s,
        )
        return f"no object-left-room from {keys.prefix} within {wait_s:g} s"
    finally:
        subscriber.undeclare()
