"""Pose estimators: the carpet paper's (eq. 3-7) and a least-squares rigid fit with rejection.

The object agent calls :func:`estimate` (``Pose | None``) or :func:`solve`
(``Pose | NoFix``, saying why there is no fix) once per scan; simulations and
benchmarks call :func:`estimate_batch` on arrays of many scans.
"""

from .api import ESTIMATORS, Estimator, cell_points, default_tolerance, estimate, estimate_batch, solve, to_pose
from .batch import FIX, NO_FIX, SINGLE, BatchPoses
from .errors import (
    BadBatchError,
    BadCellError,
    BadReadError,
    DuplicateReadError,
    LayoutError,
    UnknownEstimatorError,
    UnknownReaderError,
    UnknownTagError,
)
from .layout import ReaderLayout, carpet_info, layout_of
from .reads import carpet_named
from .result import Estimate, NoFix

__all__ = [
    "ESTIMATORS",
    "FIX",
    "NO_FIX",
    "SINGLE",
    "BadBatchError",
    "BadCellError",
    "BadReadError",
    "BatchPoses",
    "DuplicateReadError",
    "Estimate",
    "Estimator",
    "LayoutError",
    "NoFix",
    "ReaderLayout",
    "UnknownEstimatorError",
    "UnknownReaderError",
    "UnknownTagError",
    "carpet_info",
    "carpet_named",
    "cell_points",
    "default_tolerance",
    "estimate",
    "estimate_batch",
    "layout_of",
    "solve",
    "to_pose",
]
