"""The object agent: one mobile object computes its own pose and context events and publishes them.

:class:`~.agent.ObjectAgent` is the agent (pose, events, sequence numbers, state
queryable, the scan loop over its :class:`~.pool.ReaderPool`);
:func:`~.build.build_object_agent` makes one from the deployment with its readers
opened, its estimator and its KQML reporter.
"""
