"""The context-management agent: the room's current state, derived context events and their queries.

=====================  =====================================================================
module                 what
=====================  =====================================================================
:mod:`.agent`          :class:`~.agent.ContextAgent`: the streams in, events and answers out
:mod:`.intake`         samples and token changes validated (the admission) and applied to the state
:mod:`.rebuild`        the state gathered from the live agents at start
:mod:`.queries`        answers to ``<prefix>/context/**``
:mod:`.kqml_provider`  KQML questions and tells on the live state (tells from objects' reporters only)
:mod:`.state`          the pure, I/O-free state, one part per rule (see its package)
:mod:`.errors`         ``ContextError`` and ``QueryError``
=====================  =====================================================================
"""
