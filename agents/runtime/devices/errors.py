"""Exceptions of device drivers: readers, floor master circuits, terminals.

They keep the readers' names (a master circuit's failure is a reader failure too): code that
handles any serial device's failures handles them all.
"""

from __future__ import annotations

from roomsense.agents.runtime.errors import AgentError


class ReaderError(AgentError):
    """Base class of every device driver error; ``reader`` is the device's id, ``url`` its port."""

    def __init__(self, message: str, *, reader: str = "", url: str = "") -> None:
        self.reader = reader
        self.url = url
        super().__init__(f"reader {reader}: {message}" if reader else message)


class ReaderSpecError(ReaderError, ValueError):
    """A device spec (``<driver>:<serial-url>[?options]``) or one of its options is wrong."""


class ReaderDisconnected(ReaderError):
    """The port is gone or failed (unplugged, device closed, I/O error). ``reopen()`` may bring it back."""


class ReaderTimeout(ReaderError):
    """A polled reader did not answer at all within the scan's timeout."""


class ReaderCommandError(ReaderError):
    """The reader answered a command with a failure (no tag in the field, the tag refused a write, …)."""


class FrameError(ReaderError):
    """A frame was malformed (bad checksum, cut short, unexpected content).

    Drivers raise it internally; :meth:`ReaderDriver.scan` counts, logs and skips it.
    """

    def __init__(self, message: str, *, kind: str = "malformed", data: bytes = b"", reader: str = "") -> None:
        self.kind = kind
        self.data = data
        super().__init__(message, reader=reader)
