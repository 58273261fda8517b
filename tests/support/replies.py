"""Queries from a plain Zenoh client, as a smart-room app would send them."""

from __future__ import annotations

import json
from typing import Any

import zenoh


def get_json(session: zenoh.Session, selector: str, *, check_encoding: bool = False) -> Any:
    """The one reply to ``selector``, decoded; an error reply as ``{"error-reply": …}``.

    With ``check_encoding`` an ok reply must say it is JSON.
    """
    replies = list(session.get(selector, timeout=5.0))
    assert len(replies) == 1, selector
    reply = replies[0]
    if reply.ok is None:
        return {"error-reply": json.loads(reply.err.payload.to_bytes())}
    if check_encoding:
        assert str(reply.ok.encoding).startswith("application/json")
    return json.loads(reply.ok.payload.to_bytes())
