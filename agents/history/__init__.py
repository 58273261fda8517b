"""The movement-history store: every pose and event of the room, durable and queryable by time.

In a building one store keeps every room (``roomsense agent history --room building``), or a room
keeps its own (``[rooms.history]``); every row knows its room.

==================  ===================================================================
module              what
==================  ===================================================================
:mod:`.agent`       :class:`~.agent.HistoryAgent`, the agent that ties the parts together
:mod:`.ingest`      samples → rows, sequence numbers per object
:mod:`.backfill`    gap repair from the object agents' rings; lost vs. restarted (``seq_base``)
:mod:`.gaps`        which numbers of each object are missing
:mod:`.store`       rows committed in batches into a backend; the spool, the health check
:mod:`.health`      what is wrong with the store now, since when, and past incidents
:mod:`.quarantine`  rows the store could not take, set aside with the reason
:mod:`.backends`    the storage interface, :func:`~.backends.open_backend`, SQLite, PostgreSQL
:mod:`.queries`     answers to ``<prefix>/history/**``
:mod:`.scope`       which rooms a store keeps and which history keys it answers
:mod:`.timeparse`   times and ``_time`` ranges of queries
:mod:`.records`     the rows, and what makes one storable
:mod:`.errors`      the store's exception hierarchy
==================  ===================================================================
"""
