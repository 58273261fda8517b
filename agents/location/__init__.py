"""Terminals over tag grids: the location server, terminal agents (server- or user-based), the ``sim://`` reader."""
