"""The object agent: one mobile object computes its own pose and context events and publishes them.

:class:`~.agent.ObjectAgent` is the per-scan core (pose, events, sequence
numbers, state queryable); :mod:`.runner` drives it from the object's readers
at the deployment's ``scan_hz``.
"""
