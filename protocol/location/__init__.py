"""Terminals over UHF tag grids: tag-position repositories and positioning algorithms."""
