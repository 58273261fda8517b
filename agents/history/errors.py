"""Exceptions raised by the history store."""

from __future__ import annotations

from roomsense.agents.runtime.errors import AgentError, DatabaseError, QueryRefused, UsageError


class HistoryError(AgentError):
    """Base class of the history store's errors."""


class BackendError(HistoryError, DatabaseError):
    """The database cannot be opened, migrated or written; the message names the database."""


class BackendUnavailable(BackendError):
    """The backend's driver is missing or its server cannot be reached."""


class HistoryQueryError(HistoryError, QueryRefused, ValueError):
    """A history query names an unknown key or carries a bad parameter; it is answered as an error reply."""


class TimeSyntaxError(HistoryQueryError):
    """A time, duration or ``_time`` range could not be parsed; the message quotes it."""


class StorageError(BackendError):
    """The database cannot take writes right now (full, read-only, I/O error, unreachable); nothing was stored."""


class ScopeError(HistoryError, UsageError):
    """A store asked for rooms it may not keep (another store keeps them); the message says which store does."""
