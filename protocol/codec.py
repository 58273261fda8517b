"""JSON (default) and MessagePack codecs for the message schemas.

Payloads are JSON so that any language can read them; MessagePack is there for
links where bytes count. The encoding string put on every Zenoh sample is
``application/json;roomsense/<schema>`` (or ``application/msgpack;…``), where
``<schema>`` is the message's tag value.
"""

from __future__ import annotations

from functools import cache
from typing import Any, Literal, TypeVar, overload

import msgspec

from .errors import DecodeError, FormatError
from .messages import SCHEMAS

Format = Literal["json", "msgpack"]
T = TypeVar("T")

MIME: dict[str, str] = {"json": "application/json", "msgpack": "application/msgpack"}
SCHEMA_PREFIX = "roomsense/"

_json_encoder = msgspec.json.Encoder()
_msgpack_encoder = msgspec.msgpack.Encoder()


def encode(message: Any, fmt: Format = "json") -> bytes:
    """Encode a message (or any msgspec-encodable value) to bytes."""
    if fmt == "json":
        return _json_encoder.encode(message)
    if fmt == "msgpack":
        return _msgpack_encoder.encode(message)
    raise _unknown_format(fmt)


@cache
def _decoder(kind: Any, fmt: Format) -> msgspec.json.Decoder[Any] | msgspec.msgpack.Decoder[Any]:
    if fmt == "json":
        return msgspec.json.Decoder(kind)
    if fmt == "msgpack":
        return msgspec.msgpack.Decoder(kind)
    raise _unknown_format(fmt)


@overload
def decode(payload: bytes | bytearray | memoryview, kind: type[T], fmt: Format = "json") -> T: ...
@overload
def decode(payload: bytes | bytearray | memoryview, kind: Any, fmt: Format = "json") -> Any: ...
def decode(payload: bytes | bytearray | memoryview, kind: Any, fmt: Format = "json") -> Any:
    """Decode ``payload`` as ``kind`` (a message class, a tagged union such as ``AnyMessage``, a ``list[…]``).

    Raises :class:`DecodeError` naming what was wrong and where
    (``Expected `float`, got `str` - at `$.x```).
    """
    try:
        return _decoder(kind, fmt).decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise DecodeError(f"bad {fmt} payload for {_kind_name(kind)}: {exc}") from exc


def encoding_for(message: Any, fmt: Format = "json") -> str:
    """The encoding string for a message: MIME type plus ``roomsense/<schema>``."""
    schema = SCHEMAS.get(type(message))
    mime = MIME[fmt]
    return f"{mime};{SCHEMA_PREFIX}{schema}" if schema else mime


def format_of(encoding: str) -> Format:
    """The payload format named by an encoding string (JSON when it names none we know)."""
    return "msgpack" if encoding.startswith(MIME["msgpack"]) else "json"


def _kind_name(kind: Any) -> str:
    return getattr(kind, "__name__", None) or str(kind)


def _unknown_format(fmt: str) -> FormatError:
    return FormatError(f"unknown payload format {fmt!r} (known: json, msgpack)")
