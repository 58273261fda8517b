"""The movement-history store: every pose and event of the room, durable and queryable by time.

:mod:`.sqlite` is the reusable SQLite piece (WAL connection, migrations, batch
writer); :mod:`.backend` defines the storage interface with its SQLite and
PostgreSQL implementations; :mod:`.agent` subscribes, stores, backfills gaps
from the object agents' rings and answers ``<prefix>/history/**``.
"""
