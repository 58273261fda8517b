"""Opening sessions and the small verbs every agent speaks on them: stamp, put, decode, reply.

Zenoh rules this module encodes: clients and peers do not timestamp samples,
so every put carries ``session.new_timestamp()``; every put names its schema in
its encoding (``application/json;roomsense/<schema>``); query replies are JSON.
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError

from .errors import SessionError, StoppedWaiting
from .zenoh_config import zenoh_config

JSON_ENCODING = "application/json"


def open_session(
    deployment: Deployment | None = None,
    *,
    wait_s: float | None = 0.0,
    announce: Callable[[str], None] | None = None,
    stop: threading.Event | None = None,
    **overrides: Any,
) -> zenoh.Session:
    """Open a session for the deployment; the caller closes it (``with open_session(d) as session:``).

    ``overrides``: :func:`~.zenoh_config.zenoh_config`'s keywords (``mode``, ``connect``, ``listen``, ``config_file``,
    and ``as_agent``: the (kind, id) whose identity a secure deployment's session takes; none is an app's).
    When no router answers, it tries again for ``wait_s`` seconds (``None``: until one does), saying once
    through ``announce`` what it waits for; then the :class:`SessionError` names the endpoints and the remedy.
    A set ``stop`` (a signal's, see :func:`~.lifetime.stop_on_signals`) ends the wait with :class:`StoppedWaiting`.
    """
    conf = zenoh_config(deployment, **overrides)
    deadline = None if wait_s is None else time.monotonic() + wait_s
    said = False
    while True:
        try:
            return zenoh.open(conf)
        except Exception as exc:
            reason = zenoh_reason(exc)
            if "Unable to connect" not in reason:
                raise SessionError(f"cannot open zenoh session: {reason}") from None
            endpoints = ", ".join(json.loads(conf.get_json("connect/endpoints")))
            if deadline is not None and time.monotonic() >= deadline:
                waited = f" (waited {wait_s:g} s)" if wait_s else ""
                secure = _secure_refusal(conf)
                if secure:
                    raise SessionError(
                        f"cannot open zenoh session: no router accepted it on {endpoints}{waited}{secure}"
                    ) from None
                raise SessionError(
                    f"cannot open zenoh session: no router accepted it on {endpoints}{waited}. Is one running "
                    "there (`roomsense up`, `roomsense router`), with this deployment's TLS and user/password "
                    "settings? Give another with --connect, or wait for it with --wait SECONDS"
                ) from None
            if not said and announce is not None:
                bound = "" if deadline is None else f" for up to {wait_s:g} s"
                announce(f"waiting for a zenoh router on {endpoints}{bound} (Ctrl-C stops)")
                said = True
            if stop is None:
                time.sleep(0.5)
            elif stop.wait(0.5):
                raise StoppedWaiting(f"stopped while waiting for a zenoh router on {endpoints}") from None


def _secure_refusal(conf: zenoh.Config) -> str:
    """For a session of the secure profile, what to check when no router accepts it (the router says no more)."""
    user = json.loads(conf.get_json("transport/auth/usrpwd/user"))
    if not user:
        return ""
    return (
        f" as identity {user}: is the router up there, with this deployment's credentials (the same CA and "
        "users.txt; `roomsense credentials` renewed since it started?), and is the password file of "
        f"{user} the one it knows? Wait for it with --wait SECONDS"
    )


_RUST_PLACE = re.compile(r"\s*\]?\s*at /\S+?\.rs:\d+\.?")


def zenoh_reason(exc: BaseException) -> str:
    """A Zenoh error's text without the Rust source places it carries (``at …/orchestrator.rs:447``)."""
    return _RUST_PLACE.sub("", str(exc)).strip(" .]")


# ---------------------------------------------------------------- publishing


def stamp(session: zenoh.Session) -> tuple[float, str, zenoh.Timestamp]:
    """A fresh HLC timestamp from the session: ``(unix seconds, hlc string, timestamp)``."""
    timestamp = session.new_timestamp()
    return timestamp.get_time_as_ntp64().as_secs_f64(), str(timestamp), timestamp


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


# ---------------------------------------------------------------- receiving


def decode_sample(sample: zenoh.Sample, kind: Any) -> Any:
    """Decode a sample's payload as ``kind``; a :class:`DecodeError` names the key and the bad field."""
    try:
        return codec.decode(sample.payload.to_bytes(), kind, codec.format_of(str(sample.encoding)))
    except DecodeError as exc:
        raise DecodeError(f"{sample.key_expr}: {exc}") from exc


def decode_object_message(payload: bytes, kind: Any, fmt: codec.Format, object_id: str, noun: str) -> Any:
    """A message published under ``objects/<object_id>/…``; one that names another object is a :class:`DecodeError`."""
    message = codec.decode(payload, kind, fmt)
    if message.object != object_id:
        raise DecodeError(f"{noun} of {message.object!r} published under object {object_id!r}")
    return message


def query_params(query: zenoh.Query | zenoh.Selector | str) -> dict[str, str]:
    """A selector's parameters as a dict, Zenoh's own ones (``_time=[now(-1h)..]``) included as given.

    Zenoh separates parameters with ``;``; ``&``-separated ones (as in URLs) are accepted too.
    """
    parameters = zenoh.Parameters(query.partition("?")[2]) if isinstance(query, str) else query.parameters
    params: dict[str, str] = {}
    pairs: Iterable[tuple[str, str]] = parameters  # type: ignore[assignment]  # zenoh declares __iter__ as returning a list
    for name, value in pairs:
        if "&" in value:
            first, *rest = value.split("&")
            params[name] = first
            for pair in rest:
                extra, _, extra_value = pair.partition("=")
                if extra:
                    params[extra] = extra_value
        else:
            params[name] = value
    return params


# ---------------------------------------------------------------- replying


def _json_default(value: Any) -> Any:
    if isinstance(value, set | frozenset):
        return sorted(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")


_reply_encoder = msgspec.json.Encoder(enc_hook=_json_default)


def reply_json(query: zenoh.Query, key: str, value: Any) -> None:
    """Reply to ``query`` on ``key`` with ``value`` (a Struct, dict, list… or JSON bytes as they are)."""
    payload = value if isinstance(value, bytes) else _reply_encoder.encode(value)
    query.reply(key, payload, encoding=JSON_ENCODING)


def reply_error(query: zenoh.Query, message: str) -> None:
    """Reply with an error: a JSON object ``{"error": message}``."""
    query.reply_err(_reply_encoder.encode({"error": message}), encoding=JSON_ENCODING)
