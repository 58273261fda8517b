"""Devices by spec: the grammar and registry, the reader driver base, device errors, serial transports.

Wings open every device through :func:`open_device` (``<driver>:<serial-url>[?options]``); the
drivers themselves live in the wings that know them (``readers``: RDM6300, FEIG; ``sim``: the
simulated carpet reader; ``floor``: master circuits; ``location``: simulated terminals) and are
found through entry points, so no wing imports another to open a device.
"""

from .errors import FrameError, ReaderCommandError, ReaderDisconnected, ReaderError, ReaderSpecError, ReaderTimeout
from .reader import PORT_ERRORS, ReaderDriver, ReaderStats, read_some
from .registry import (
    KINDS,
    DeviceContext,
    DeviceKind,
    DeviceScope,
    DeviceSpec,
    convert_option,
    driver_class,
    known_drivers,
    open_device,
    open_reader,
    parse_spec,
    register_driver,
)

__all__ = [
    "KINDS",
    "PORT_ERRORS",
    "DeviceContext",
    "DeviceKind",
    "DeviceScope",
    "DeviceSpec",
    "FrameError",
    "ReaderCommandError",
    "ReaderDisconnected",
    "ReaderDriver",
    "ReaderError",
    "ReaderSpecError",
    "ReaderStats",
    "ReaderTimeout",
    "convert_option",
    "driver_class",
    "known_drivers",
    "open_device",
    "open_reader",
    "parse_spec",
    "read_some",
    "register_driver",
]
