"""The building context agent: every object of the building with its room, queries and KQML across rooms.

=====================  =====================================================================
module                 what
=====================  =====================================================================
:mod:`.agent`          :class:`~.agent.BuildingContextAgent`: every room's streams in, room changes and answers out
:mod:`.state`          the pure state: each object's room (containment with hysteresis) and latest pose
:mod:`.intake`         samples and token changes of every room validated (the admission) onto the state
:mod:`.rebuild`        the state gathered from every room's live agents at start
:mod:`.queries`        answers to ``<site>/building/context/**``
:mod:`.kqml_provider`  ``(in-room ?obj ?room)``, ``(pose ?obj …)`` and ``(lost ?obj)`` on the building's facilitator
:mod:`.events`         ``object-changed-room``, the building's event
:mod:`.errors`         ``BuildingError`` and ``QueryError``
=====================  =====================================================================
"""
