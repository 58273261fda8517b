"""The room, seen: ``roomsense web``, a live map of the room in the browser, with time travel.

=====================  =====================================================================
module                 what
=====================  =====================================================================
:mod:`.scene`          the deployment drawn to scale: rooms, carpets and their tags, zones, floors, grids
:mod:`.names`          the floors' students: the deployment's and the registry's names
:mod:`.hub`            samples from Zenoh to every open page, in batches, on the web server's loop
:mod:`.queries`        the context and history questions the page asks, as Zenoh gets
:mod:`.app`            the aiohttp application: the page, its files, ``/api/*`` and the ``/ws`` stream
:mod:`.agent`          :class:`WebAgent`: the web server as an agent of the room
=====================  =====================================================================

The page itself is ``static/`` (HTML, CSS and plain JavaScript drawing SVG; no build step).
"""

from .agent import WebAgent

__all__ = ["WebAgent"]
