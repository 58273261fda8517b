"""One reader over a fixed set of tags, with the interference paper's single-user physics.

Shared by the interference simulator (:mod:`roomsense.agents.sim.interference`) and the simulated
terminals of the location wing: an irregular read range (degree of irregularity, a profile per
degree of direction), log-normal fading on every link, and a per-tag probability of being missed
(material interference). Lengths are metres, RSS dBm. Pure numpy: no I/O; randomness comes from
the generator given.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .errors import LocationError
from .pathloss import PathLossModel

FloatArray = npt.NDArray[np.float64]
DEGREES = 360


class ReaderModelError(LocationError, ValueError):
    """A reader model was given parameters it cannot use; the message names them."""


def irregularity_profile(rng: np.random.Generator, shape: tuple[int, ...]) -> FloatArray:
    """One range profile per reader, ``shape + (360,)`` values in [0, 1], one per degree of direction.

    A random walk with steps ``U(-1, 1)`` per degree folded into [0, 1]: scaled by ``doi`` in
    :func:`irregular_range`, the range changes by at most ``doi * Rmax`` per degree, which is the
    definition of the degree of irregularity the paper takes from Wang et al. (2007).
    """
    steps = rng.uniform(-1.0, 1.0, size=(*shape, DEGREES))
    start = rng.uniform(0.0, 2.0, size=(*shape, 1))
    return np.abs(np.mod(start + np.cumsum(steps, axis=-1), 2.0) - 1.0)


def irregular_range(read_range: float | FloatArray, doi: float, angle: FloatArray, profile: FloatArray) -> FloatArray:
    """``Rmax * (1 - doi * profile(angle))``; ``profile`` is ``angle.shape[:-1] + (360,)``."""
    degree = np.floor(np.degrees(angle)).astype(np.int64) % DEGREES
    value = np.take_along_axis(profile, degree, axis=-1)
    return read_range * (1.0 - doi * value)


class ReaderModel:
    """One terminal's reader over a fixed set of tags (metres), with the simulator's single-user physics.

    The reader keeps its irregular range profile and every tag its non-detection probability, as a
    real installation would; each :meth:`read` draws fresh fading and misses.
    """

    def __init__(
        self,
        tag_xy: npt.ArrayLike,
        *,
        read_range: float = 3.0,
        fading_var_db: float = 3.3,
        doi: float = 0.3,
        miss: float = 0.1,
        path_loss: PathLossModel | None = None,
        seed: int | np.random.Generator | None = 0,
    ) -> None:
        self.tag_xy = np.asarray(tag_xy, dtype=float).reshape(-1, 2)
        if read_range <= 0 or fading_var_db < 0 or not 0 <= doi < 1 or not 0 <= miss <= 1:
            raise ReaderModelError(
                f"reader model: need read_range > 0, fading_var_db >= 0, 0 <= doi < 1, 0 <= miss <= 1 "
                f"(got {read_range}, {fading_var_db}, {doi}, {miss})"
            )
        self.read_range = read_range
        self.sigma_db = math.sqrt(fading_var_db)
        self.doi = doi
        self.path_loss = path_loss or PathLossModel()
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.profile = irregularity_profile(self.rng, ())
        self.p_miss = self.rng.uniform(0.0, miss, size=len(self.tag_xy)) if miss > 0 else np.zeros(len(self.tag_xy))

    def read(self, position: tuple[float, float]) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """Indices of the tags read from ``position`` and their RSS (dBm), strongest first."""
        delta = self.tag_xy - np.asarray(position, dtype=float)
        distance = np.hypot(delta[:, 0], delta[:, 1])
        angle = np.arctan2(delta[:, 1], delta[:, 0])
        reach = irregular_range(self.read_range, self.doi, angle, self.profile)
        fading = (
            self.rng.normal(0.0, self.sigma_db, size=distance.shape) if self.sigma_db > 0 else np.zeros_like(distance)
        )
        detected = distance * self.path_loss.range_factor(fading) <= reach
        detected &= self.rng.random(distance.shape) >= self.p_miss
        index = np.flatnonzero(detected)
        rss = self.path_loss.rss(distance[index], fading[index])
        order = np.argsort(-rss)
        return index[order], rss[order]
