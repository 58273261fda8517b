"""Exceptions of the floor wing.

Master-circuit errors are device errors too (:mod:`roomsense.agents.runtime.devices.errors`), so code that
handles any serial device's failures handles a master's as well.
"""

from __future__ import annotations

from roomsense.agents.runtime.devices.errors import FrameError, ReaderDisconnected, ReaderError, ReaderTimeout
from roomsense.agents.runtime.errors import AgentError


class FloorError(AgentError):
    """Base class of every error raised by roomsense.agents.floor."""


class MasterError(FloorError, ReaderError):
    """A poll of a master circuit failed; ``master`` and ``tile`` say which one."""

    def __init__(self, message: str, *, master: str, tile: int | None = None) -> None:
        self.master = master
        self.tile = tile
        text = f"tile {tile}: {message}" if tile is not None else message
        ReaderError.__init__(self, text, reader=master)
        self.args = (f"master {master}: {text}",)


class MasterDisconnected(MasterError, ReaderDisconnected):
    """The master's serial port cannot be opened or went away."""


class MasterTimeout(MasterError, ReaderTimeout):
    """The master did not answer the W bytes of a poll in time."""


class MasterGarbled(MasterError, FrameError):
    """The master answered bytes that are not a valid frame (see ``roomsense.protocol.floor.frame``)."""

    def __init__(self, message: str, *, master: str, tile: int | None = None, data: bytes = b"") -> None:
        super().__init__(message, master=master, tile=tile)
        self.kind = "malformed"
        self.data = data


class RegistryError(FloorError):
    """The student registry cannot be opened, or an entry is invalid."""
