"""One device grammar and one registry: readers, floor master circuits and terminals, by spec.

Spec grammar: ``<driver>:<serial-url>[?option=value&…]``.

=================================================  ==============================================
spec                                               opens
=================================================  ==============================================
``rdm6300:///dev/ttyUSB0``                         ``/dev/ttyUSB0`` (a ``//`` before an absolute path is dropped)
``rdm6300:/dev/ttyUSB0``, ``rdm6300:COM3``         the device path as written
``rdm6300:loop://``                                pyserial's loopback
``rdm6300:socket://127.0.0.1:5000``                a TCP serial bridge (``rfc2217://`` works too)
``feig:///dev/ttyUSB1?address=255&baud=38400``     query parameters are driver options
``master:///dev/ttyUSB0?baud=38400``               a floor's master circuit
``sim://``                                         the simulated device of its kind (no port)
=================================================  ==============================================

Every device has a *kind*: ``reader`` (an object's carpet reader: one tag per scan), ``master``
(a floor's master circuit: tiles polled in turn) or ``terminal`` (a terminal's reader over a tag
grid: the tags of one scan window). A driver name is looked up among its kind's drivers; a
terminal can also use any reader driver (the terminal reads it over a window). The simulated
devices (``sim``) are ordinary drivers of each kind.

Drivers are registered by entry points of the installed distributions, groups
``roomsense.readers``, ``roomsense.masters`` and ``roomsense.terminals`` (``name = "module:Class"``),
so a package of one's own can add drivers; :func:`register_driver` adds one at run time.
A driver class has ``option_types`` (the spec options it takes besides ``baud`` and ``lazy``),
``needs_port`` and a ``from_spec(spec, context, **options)`` class method.

Query parameters a driver knows are driver options; on a pyserial URL (``loop://``, ``socket://`` …)
the others stay in the URL for pyserial (``socket://host:port?logging=debug``), on a device path
they are an error. Keyword options given to :func:`open_device` override the spec's.
"""

from __future__ import annotations

import importlib
import re
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Literal, TypeVar
from urllib.parse import parse_qsl, urlencode

from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import CarpetCell

from .errors import ReaderSpecError

DeviceKind = Literal["reader", "master", "terminal"]
KINDS: tuple[DeviceKind, ...] = ("reader", "master", "terminal")
ENTRY_POINT_GROUPS: Mapping[DeviceKind, str] = {kind: f"roomsense.{kind}s" for kind in KINDS}
COMMON_OPTIONS: Mapping[str, type] = {"baud": int, "lazy": bool}

_NAME = re.compile(r"^[a-z][a-z0-9_\-]*$")
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}
T = TypeVar("T")


# ---------------------------------------------------------------- what a driver is opened with


class DeviceScope:
    """What the devices one agent opens share: a simulated world, a bus several readers hang on.

    ``scope.shared(key, make)`` returns the value made for ``key`` the first time; :meth:`close`
    (the agent's, at its end) closes every shared value that has a ``close()``, last made first.
    """

    def __init__(self) -> None:
        self._values: dict[object, Any] = {}
        self._lock = threading.Lock()

    def shared(self, key: object, make: Callable[[], T]) -> T:
        with self._lock:
            if key not in self._values:
                self._values[key] = make()
            value: T = self._values[key]
            return value

    def values(self) -> list[Any]:
        with self._lock:
            return list(self._values.values())

    def close(self) -> None:
        with self._lock:
            values, self._values = list(self._values.values()), {}
        for value in reversed(values):
            close = getattr(value, "close", None)
            if callable(close):
                close()


@dataclass(frozen=True)
class DeviceContext:
    """Where a device sits: its id, the deployment and the entries it belongs to, and its agent's scope.

    Hardware drivers use :attr:`name`, :attr:`tag_map` and :attr:`carpet`; simulated ones also the
    deployment, :attr:`owner` (the ``ObjectConfig``, ``FloorConfig`` or ``TerminalConfig``), :attr:`config`
    (the device's own ``ReaderConfig`` or ``MasterConfig``) and :attr:`scope`.
    """

    name: str = "device"
    deployment: Deployment | None = None
    owner: Any = None
    config: Any = None
    tag_map: Mapping[str, CarpetCell] | None = None
    carpet: str = ""
    scope: DeviceScope = field(default_factory=DeviceScope)


@dataclass(frozen=True, slots=True)
class DeviceSpec:
    """A parsed spec: driver name, the URL handed to pyserial, and the raw option strings."""

    kind: DeviceKind
    driver: str
    url: str
    options: dict[str, str] = field(default_factory=dict)
    text: str = ""
    """The spec as written."""


# ---------------------------------------------------------------- the registry


class _Registry:
    def __init__(self) -> None:
        self._drivers: dict[DeviceKind, dict[str, Any]] = {kind: {} for kind in KINDS}
        self._loaded: set[DeviceKind] = set()
        self._lock = threading.Lock()

    def _table(self, kind: DeviceKind) -> dict[str, Any]:
        if kind not in self._drivers:
            raise ReaderSpecError(f"unknown device kind {kind!r} (known: {', '.join(KINDS)})")
        with self._lock:
            if kind not in self._loaded:
                self._loaded.add(kind)
                for entry in entry_points(group=ENTRY_POINT_GROUPS[kind]):
                    self._drivers[kind].setdefault(entry.name, entry.value)
            return self._drivers[kind]

    def register(self, kind: DeviceKind, name: str, target: type | str) -> None:
        if not _NAME.match(name):
            raise ReaderSpecError(f"driver name {name!r} must be lower-case letters, digits, '_' or '-'")
        self._table(kind)[name] = target

    def names(self, kind: DeviceKind) -> tuple[str, ...]:
        return tuple(sorted(self._table(kind)))

    def find(self, kind: DeviceKind, name: str) -> type | None:
        table = self._table(kind)
        target = table.get(name)
        if isinstance(target, str):
            module, _, attribute = target.partition(":")
            try:
                target = getattr(importlib.import_module(module), attribute)
            except (ImportError, AttributeError) as exc:
                raise ReaderSpecError(f"{kind} driver {name!r} ({table[name]}) cannot be loaded: {exc}") from exc
            table[name] = target
        return target


_registry = _Registry()


def register_driver(kind: DeviceKind, name: str, target: type | str) -> None:
    """Make ``target`` (a class, or ``"module:Class"`` loaded on first use) the ``kind`` driver ``name``."""
    _registry.register(kind, name, target)


def known_drivers(kind: DeviceKind = "reader") -> tuple[str, ...]:
    """The driver names a spec of ``kind`` may use (for terminals: their own and every reader driver)."""
    names = set(_registry.names(kind))
    if kind == "terminal":
        names |= set(_registry.names("reader"))
    return tuple(sorted(names))


def driver_class(kind: DeviceKind, name: str) -> type:
    """The class of ``kind`` driver ``name``; a terminal falls back to the reader driver of that name."""
    cls = _registry.find(kind, name)
    if cls is None and kind == "terminal":
        cls = _registry.find("reader", name)
    if cls is None:
        raise ReaderSpecError(f"unknown {kind} driver {name!r} (known: {', '.join(known_drivers(kind))})")
    return cls


# ---------------------------------------------------------------- parsing and opening


def _option_types(cls: type) -> dict[str, type]:
    return {**COMMON_OPTIONS, **getattr(cls, "option_types", {})}


def parse_spec(spec: str, kind: DeviceKind = "reader") -> DeviceSpec:
    """Split a spec into driver, URL and options (see the module docstring); raises :class:`ReaderSpecError`."""
    head, sep, rest = spec.partition(":")
    driver = head.strip().lower()
    example = "sim://" if kind == "terminal" else f"{_example_driver(kind)}:///dev/ttyUSB0"
    if not sep or not driver or "/" in driver:
        raise ReaderSpecError(f"{kind} spec {spec!r} is not '<driver>:<serial-url>' (e.g. {example!r})")
    cls = driver_class(kind, driver)
    target, _, query = rest.partition("?")
    if target.startswith("//"):
        after = target[2:]
        if after and not after.startswith("/"):
            raise ReaderSpecError(
                f"{kind} spec {spec!r}: '{driver}://{after}' is neither a device path nor a URL; "
                f"write '{driver}:///dev/…' for a device or '{driver}:<scheme>://…' for a pyserial URL"
            )
        target = after
    known = _option_types(cls)
    options: dict[str, str] = {}
    passthrough: list[tuple[str, str]] = []
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise ReaderSpecError(f"{kind} spec {spec!r}: query {query!r} is not 'name=value&…'") from None
    for name, value in pairs:
        if name in known:
            options[name] = value
        elif "://" in target:
            passthrough.append((name, value))
        else:
            raise ReaderSpecError(
                f"{kind} spec {spec!r}: unknown option {name!r} for driver {driver!r} "
                f"(known: {', '.join(sorted(known))})"
            )
    url = f"{target}?{urlencode(passthrough)}" if passthrough else target
    if not url and getattr(cls, "needs_port", True):
        raise ReaderSpecError(f"{kind} spec {spec!r} names no port (e.g. '{driver}:///dev/ttyUSB0')")
    return DeviceSpec(kind, driver, url, options, spec)


def _example_driver(kind: DeviceKind) -> str:
    return "master" if kind == "master" else "rdm6300"


def convert_option(spec: str, name: str, raw: str, kind: type) -> Any:
    """A spec option's text as the type its driver declares (``bool``: 1/0, true/false, yes/no, on/off)."""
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
        raise ReaderSpecError(f"spec {spec!r}: option {name}={raw!r} is not a valid {kind.__name__}") from None
    return text


def open_device(kind: DeviceKind, spec: str, context: DeviceContext | None = None, **options: Any) -> Any:
    """Open the ``kind`` device a spec names, for the device ``context`` describes.

    Raises :class:`ReaderSpecError` for a bad spec or option and
    :class:`~.errors.ReaderDisconnected` when the port cannot be opened (unless ``lazy=True``).
    """
    parsed = parse_spec(spec, kind)
    cls = driver_class(kind, parsed.driver)
    known = _option_types(cls)
    kwargs: dict[str, Any] = {
        name: convert_option(spec, name, raw, known[name]) for name, raw in parsed.options.items()
    }
    for name, value in options.items():
        if name not in known:
            raise ReaderSpecError(
                f"unknown option {name!r} for {kind} driver {parsed.driver!r} (known: {', '.join(sorted(known))})",
                reader=context.name if context is not None else "",
            )
        kwargs[name] = convert_option(spec, name, value, known[name]) if isinstance(value, str) else value
    return cls.from_spec(parsed, context or DeviceContext(), **kwargs)  # type: ignore[attr-defined]


def open_reader(spec: str, context: DeviceContext | None = None, **options: Any) -> Any:
    """:func:`open_device` for a ``reader``."""
    return open_device("reader", spec, context, **options)
