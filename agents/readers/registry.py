"""Reader drivers by name, opened from a spec string.

Spec grammar: ``<driver>:<serial-url>[?option=value&…]``.

=============================================  ==============================================
spec                                           opens
=============================================  ==============================================
``rdm6300:///dev/ttyUSB0``                     ``/dev/ttyUSB0`` (a ``//`` before an absolute path is dropped)
``rdm6300:/dev/ttyUSB0``, ``rdm6300:COM3``     the device path as written
``rdm6300:loop://``                            pyserial's loopback
``rdm6300:socket://127.0.0.1:5000``            a TCP serial bridge (``rfc2217://`` works too)
``feig:///dev/ttyUSB1?address=255&baud=38400``  query parameters are driver options
``sim://``                                     reads from the ``source`` callable given by the caller
=============================================  ==============================================

Query parameters the driver knows (``baud`` and its :attr:`~.base.ReaderDriver.option_types`) are
driver options; on a pyserial URL (``loop://``, ``socket://`` …) the others stay in the URL for
pyserial (``socket://host:port?logging=debug``), on a device path they are an error. Keyword options
given to :func:`open_reader` override the spec's.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qsl, urlencode

from roomsense.agents.runtime.devices.errors import ReaderSpecError
from roomsense.agents.runtime.devices.reader import ReaderDriver
from roomsense.protocol.messages import CarpetCell

from .feig import FeigReader
from .rdm6300 import Rdm6300Reader
from .sim import ReadSource, SimReader

_DRIVERS: dict[str, type[ReaderDriver]] = {}
_NAME = re.compile(r"^[a-z][a-z0-9_\-]*$")
_COMMON_OPTIONS: Mapping[str, type] = {"baud": int, "lazy": bool}
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def register_driver(cls: type[ReaderDriver]) -> type[ReaderDriver]:
    """Make ``cls`` openable by its ``driver_name`` (usable as a class decorator)."""
    name = cls.driver_name
    if not _NAME.match(name):
        raise ReaderSpecError(f"driver name {name!r} must be lower-case letters, digits, '_' or '-'")
    _DRIVERS[name] = cls
    return cls


def known_drivers() -> tuple[str, ...]:
    return tuple(sorted(_DRIVERS))


def driver_class(name: str) -> type[ReaderDriver]:
    try:
        return _DRIVERS[name]
    except KeyError:
        raise ReaderSpecError(f"unknown reader driver {name!r} (known: {', '.join(known_drivers())})") from None


for _cls in (Rdm6300Reader, FeigReader, SimReader):
    register_driver(_cls)


@dataclass(frozen=True, slots=True)
class ReaderSpec:
    """A parsed spec: driver name, the URL handed to pyserial, and the raw option strings."""

    driver: str
    url: str
    options: dict[str, str] = field(default_factory=dict)


def parse_spec(spec: str) -> ReaderSpec:
    """Split a spec into driver, URL and options (see the module docstring); raises :class:`ReaderSpecError`."""
    head, sep, rest = spec.partition(":")
    driver = head.strip().lower()
    if not sep or not driver:
        raise ReaderSpecError(f"reader spec {spec!r} is not '<driver>:<serial-url>' (e.g. 'rdm6300:///dev/ttyUSB0')")
    cls = driver_class(driver)
    target, _, query = rest.partition("?")
    if target.startswith("//"):
        after = target[2:]
        if after and not after.startswith("/"):
            raise ReaderSpecError(
                f"reader spec {spec!r}: '{driver}://{after}' is neither a device path nor a URL; "
                f"write '{driver}:///dev/…' for a device or '{driver}:<scheme>://…' for a pyserial URL"
            )
        target = after
    known = {**_COMMON_OPTIONS, **cls.option_types}
    options: dict[str, str] = {}
    passthrough: list[tuple[str, str]] = []
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise ReaderSpecError(f"reader spec {spec!r}: query {query!r} is not 'name=value&…'") from None
    for name, value in pairs:
        if name in known:
            options[name] = value
        elif "://" in target:
            passthrough.append((name, value))
        else:
            raise ReaderSpecError(
                f"reader spec {spec!r}: unknown option {name!r} for driver {driver!r} "
                f"(known: {', '.join(sorted(known))})"
            )
    url = f"{target}?{urlencode(passthrough)}" if passthrough else target
    if not url and driver != "sim":
        raise ReaderSpecError(f"reader spec {spec!r} names no port (e.g. '{driver}:///dev/ttyUSB0')")
    return ReaderSpec(driver, url, options)


def open_reader(
    spec: str,
    *,
    reader_id: str,
    tag_map: Mapping[str, CarpetCell] | None = None,
    carpet: str = "",
    source: ReadSource | None = None,
    **options: Any,
) -> ReaderDriver:
    """Open the reader a spec names. ``source`` feeds ``sim://`` readers and is ignored by the others.

    Raises :class:`ReaderSpecError` for a bad spec or option and
    :class:`~.errors.ReaderDisconnected` when the port cannot be opened (unless ``lazy=True``).
    """
    parsed = parse_spec(spec)
    cls = driver_class(parsed.driver)
    known = {**_COMMON_OPTIONS, **cls.option_types}
    kwargs: dict[str, Any] = {}
    for name, raw in parsed.options.items():
        kwargs[name] = _convert(spec, name, raw, known[name])
    for name, value in options.items():
        if name not in known:
            raise ReaderSpecError(
                f"unknown option {name!r} for driver {parsed.driver!r} (known: {', '.join(sorted(known))})",
                reader=reader_id,
            )
        kwargs[name] = _convert(spec, name, value, known[name]) if isinstance(value, str) else value
    if cls is SimReader:
        kwargs["source"] = source
    return cls(parsed.url, reader_id=reader_id, tag_map=tag_map, carpet=carpet, **kwargs)


def _convert(spec: str, name: str, raw: str, kind: type) -> Any:
    text = raw.strip()
    try:
        if kind is bool:
            if text.lower() in _TRUE:
                return True
            if text.lower() in _FALSE:
                return False
            raise ValueError(text)
        if kind is int:
            return int(text, 0)
        if kind is float:
            return float(text)
    except ValueError:
        raise ReaderSpecError(f"reader spec {spec!r}: option {name}={raw!r} is not a valid {kind.__name__}") from None
    return text
