"""Terminals over UHF tag grids: tag-position repositories and positioning algorithms.

Pure numpy, no I/O: :mod:`.algorithms` (SA, WA, ML, NLS in batch form), :mod:`.pathloss`
(eq. 1-3), :mod:`.timing` (Aloha reading time, MLT), :mod:`.repository` (tag id -> position),
:mod:`.estimator` (TagList -> LocationEstimate) and :mod:`.validate` (deployment checks).
"""
