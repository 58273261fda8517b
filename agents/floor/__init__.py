"""The interactive floor (E-Playground): master drivers (``master:``, ``sim://``), student registry, floor agent."""
