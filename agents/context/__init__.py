"""The context-management agent: the room's current state, derived context events and their queries.

:class:`~.state.ContextState` is the pure, I/O-free core (latest poses, zones
with hysteresis, proximity, facing, liveness, floor tiles, k-nearest
queries); :mod:`.agent` wires it to Zenoh; :mod:`.kqml_provider` answers
KQML questions from it.
"""
