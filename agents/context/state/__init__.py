"""The context state: pure, I/O-free, one part per rule behind :class:`ContextState`.

==================  ==========================================================
module              what
==================  ==========================================================
:mod:`.room`        :class:`ContextState`: the public face; liveness; queries
:mod:`.roster`      :class:`Tracked` records and the per-row numpy arrays
:mod:`.events`      :class:`EventSource`: derived events numbered by one counter
:mod:`.membership`  zones entered and left, with the uncertainty circle
:mod:`.proximity`   near pairs with a distance hysteresis (bucket grid)
:mod:`.facing`      objects and zones in view (vectorised, batched)
:mod:`.tiles`       players on floor tiles
:mod:`.zones`       zone polygons and their grid index
:mod:`.grid`        the bucket grid of the proximity rule
:mod:`.settings`    :class:`StateSettings`, from ``[context]``
==================  ==========================================================
"""

from .room import ContextState
from .roster import Tracked
from .settings import StateSettings
from .zones import ZoneShape

__all__ = ["ContextState", "StateSettings", "Tracked", "ZoneShape"]
