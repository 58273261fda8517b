"""The interactive floor (E-Playground): master-circuit driver, simulated masters, student registry, floor agent."""
