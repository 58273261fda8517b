"""RFID reader drivers (RDM6300, FEIG ISO 15693) and simulated reader devices that speak their bytes.

The drivers subclass :class:`roomsense.agents.runtime.devices.ReaderDriver` and are registered by the
distribution's entry points (``roomsense.readers``): they are opened by spec through
:func:`roomsense.agents.runtime.devices.open_device`, never imported by the agents that use them.
:mod:`.simdevice` holds the simulated devices (``roomsense reader simulate``, tests, benchmarks).
"""
