"""The challenge handshake of the facilitator (on when the server has a ``secret`` or ``credentials``).

1. On connect the server sends ``(challenge :sender facilitator :nonce "<32 hex digits>")``.
2. The client answers ``(authenticate :nonce "<same nonce>" :digest "<hex>" :reply-with r1)``
   where ``digest = HMAC-SHA256(key=secret UTF-8, msg=nonce ASCII)`` in lower-case hex. With
   per-agent credentials it names itself, ``(authenticate :user "object.tv" :nonce … :digest …)``,
   and the secret is that user's own password; the connection then speaks, and may register,
   only as that name.
3. The server replies ``(reply :sender facilitator :in-reply-to r1 :content authenticated)``.
   Anything else first, or a wrong digest, gets one ``(error :comment "...")`` and the
   connection is closed.

The secret never crosses the wire and a fresh nonce per connection defeats replay. The
handshake authenticates, it does not encrypt: run it over TLS (the server's and the client's
``ssl`` contexts) or a trusted network.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from .message import Performative
from .syntax import KString

__all__ = ["answer", "challenge", "digest", "new_nonce", "verify"]


def new_nonce() -> str:
    return secrets.token_hex(16)


def digest(secret: str, nonce: str) -> str:
    return hmac.new(secret.encode(), nonce.encode("ascii", "replace"), hashlib.sha256).hexdigest()


def verify(secret: str, nonce: str, offered: str) -> bool:
    return hmac.compare_digest(digest(secret, nonce), offered.strip().lower())


def challenge(server_name: str, nonce: str) -> Performative:
    return Performative("challenge", [(":sender", server_name), (":nonce", KString(nonce))])


def answer(
    challenge_message: Performative, secret: str, *, user: str | None = None, reply_with: str = "auth-1"
) -> Performative:
    """The ``authenticate`` message answering a server's ``challenge`` (as ``user``, with that user's password)."""
    nonce = challenge_message.gets("nonce") or ""
    fields: list[tuple[str, object]] = [] if user is None else [(":user", KString(user))]
    fields += [(":nonce", KString(nonce)), (":digest", KString(digest(secret, nonce))), (":reply-with", reply_with)]
    return Performative("authenticate", fields)
