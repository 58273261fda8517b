"""Simulated physics and motion: carpets, scripted objects, interference, and the ``sim`` carpet reader.

A simulation set up wrongly raises :class:`roomsense.agents.runtime.errors.SimulationError`.
"""
