"""RFID reader drivers (RDM6300, FEIG ISO 15693, ``sim://``), their registry and simulated devices."""

from roomsense.agents.runtime.devices.errors import (
    FrameError,
    ReaderCommandError,
    ReaderDisconnected,
    ReaderError,
    ReaderSpecError,
    ReaderTimeout,
)
from roomsense.agents.runtime.devices.reader import ReaderDriver, ReaderStats

from .feig import FeigReader
from .rdm6300 import Rdm6300Reader
from .registry import ReaderSpec, driver_class, known_drivers, open_reader, parse_spec, register_driver
from .sim import ReadSource, SimReader

__all__ = [
    "FeigReader",
    "FrameError",
    "Rdm6300Reader",
    "ReadSource",
    "ReaderCommandError",
    "ReaderDisconnected",
    "ReaderDriver",
    "ReaderError",
    "ReaderSpec",
    "ReaderSpecError",
    "ReaderStats",
    "ReaderTimeout",
    "SimReader",
    "driver_class",
    "known_drivers",
    "open_reader",
    "parse_spec",
    "register_driver",
]
