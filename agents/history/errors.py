"""Exceptions raised by the history store."""

from __future__ import annotations

from roomsense.agents.errors import AgentError


class HistoryError(AgentError):
    """Base class of the history store's errors."""


class BackendError(HistoryError):
    """The database cannot be opened, migrated or written; the message names the database."""


class BackendUnavailable(BackendError):
    """The backend's driver is missing or its server cannot be reached."""


class TimeSyntaxError(HistoryError, ValueError):
    """A time, duration or ``_time`` range could not be parsed; the message quotes it."""


class HistoryQueryError(HistoryError, ValueError):
    """A history query names an unknown key or carries a bad parameter."""
