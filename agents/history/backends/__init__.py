"""Where the history store keeps its rows: the interface and shared SQL (:mod:`.base`), one module per database.

:func:`open_backend` picks the implementation by URL and imports only that one,
so psycopg is needed only when a PostgreSQL URL is given.
"""

from __future__ import annotations

from roomsense.agents.history.errors import BackendError

from .base import INTERVAL_KINDS, HistoryBackend, Rooms, SqlHistoryBackend, split_rows


def open_backend(url: str, *, synchronous: str = "NORMAL") -> HistoryBackend:
    """``sqlite:///path`` or a plain path (stdlib sqlite3), or ``postgresql://…`` (psycopg, the ``postgres`` extra).

    The URL is taken as it is: a relative SQLite path is relative to the current directory.
    """
    if url.startswith(("postgresql://", "postgres://")):
        from .postgres import PostgresBackend

        return PostgresBackend(url)
    if url.startswith("sqlite://") or "://" not in url:
        from .sqlite import SqliteBackend

        return SqliteBackend(url, synchronous=synchronous)
    raise BackendError(f"unknown history database URL {url!r} (use sqlite:///path or postgresql://…)")


__all__ = ["INTERVAL_KINDS", "HistoryBackend", "Rooms", "SqlHistoryBackend", "open_backend", "split_rows"]
