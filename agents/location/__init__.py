"""Terminals over tag grids: the location server (network-based) and terminal agents (user-based or simulated)."""
