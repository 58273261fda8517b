"""TagList -> LocationEstimate: the positioning step shared by the location server and user-based terminals.

Positions are room centimetres; the path-loss model works in metres, so ranges are scaled by
``cm_per_m``. Tags the repository does not know are left out and flagged, duplicates keep their
strongest reading, an RSS that is not a plausible measurement is dropped and flagged, and an
algorithm that lacks what it needs falls back (``ml``/``nls`` to ``wa`` without three ranged
tags, ``wa`` to ``sa`` without RSS), saying so in ``quality``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from roomsense.protocol.messages import LocationEstimate, TagList

from .algorithms import (
    check_algorithm,
    multilateration_batch,
    nonlinear_batch,
    simple_average_batch,
    weighted_average_batch,
)
from .config import PathLossConfig, TagGridConfig
from .errors import NoTagsError
from .pathloss import PathLossModel
from .repository import TagRepository

CM_PER_M = 100.0
RSS_RANGE_DBM = (-200.0, 50.0)
"""RSS outside this range (or not finite) is not a measurement: the tag counts as read without RSS."""


def path_loss_model(config: PathLossConfig) -> PathLossModel:
    return PathLossModel(
        tx_power_dbm=config.tx_power_dbm,
        pl0_db=config.pl0_db,
        d0=config.d0_m,
        exponent=config.exponent,
        min_distance=config.min_distance_m,
    )


class LocationEstimator:
    """Estimates terminals' positions from their tag lists against one repository."""

    def __init__(
        self,
        repository: TagRepository,
        path_loss: Mapping[str, PathLossModel] | PathLossModel = PathLossModel(),
        *,
        cm_per_m: float = CM_PER_M,
    ) -> None:
        self.repository = repository
        self._models = path_loss
        self.cm_per_m = cm_per_m

    @classmethod
    def for_grids(cls, repository: TagRepository, grids: tuple[TagGridConfig, ...]) -> LocationEstimator:
        return cls(repository, {grid.id: path_loss_model(grid.path_loss) for grid in grids})

    def model_for(self, tag: str) -> PathLossModel:
        if isinstance(self._models, PathLossModel):
            return self._models
        grid = self.repository.grid_of.get(tag, "")
        return self._models.get(grid) or PathLossModel()

    def _ranges(self, tags: list[str], rss: np.ndarray) -> np.ndarray:
        """Ranges in cm from RSS through each tag's grid model (one vectorized call per grid)."""
        if isinstance(self._models, PathLossModel):
            return self._models.distance(rss) * self.cm_per_m
        ranges = np.empty(len(tags))
        grids = np.array([self.repository.grid_of.get(t, "") for t in tags])
        for grid in np.unique(grids):
            chosen = grids == grid
            model = self._models.get(str(grid)) or PathLossModel()
            ranges[chosen] = model.distance(rss[chosen]) * self.cm_per_m
        return ranges

    def estimate(self, taglist: TagList, algorithm: str = "wa") -> LocationEstimate:
        """The terminal's position; raises :class:`NoTagsError` when no listed tag is known."""
        name = check_algorithm(algorithm)
        strongest: dict[str, float | None] = {}
        unknown = 0
        duplicates = 0
        bad_rss = 0
        for detected in taglist.tags:
            if detected.tag not in self.repository:
                unknown += 1
                continue
            rss = detected.rss
            if rss is not None and not (math.isfinite(rss) and RSS_RANGE_DBM[0] <= rss <= RSS_RANGE_DBM[1]):
                bad_rss += 1
                rss = None
            if detected.tag in strongest:
                duplicates += 1
                previous = strongest[detected.tag]
                if previous is not None and (rss is None or rss <= previous):
                    continue
            strongest[detected.tag] = rss
        if not strongest:
            raise NoTagsError(
                f"terminal {taglist.terminal!r} seq {taglist.seq}: none of its {len(taglist.tags)} tags "
                "is in the repository"
            )
        quality: list[str] = []
        if unknown:
            quality.append(f"unknown-tags:{unknown}")
        if duplicates:
            quality.append(f"duplicate-tags:{duplicates}")
        if bad_rss:
            quality.append(f"bad-rss:{bad_rss}")
        tags = list(strongest)
        xy = np.array([self.repository.position(t) for t in tags], dtype=float)
        ranged = [t for t in tags if strongest[t] is not None]
        x, y, used, used_algorithm = self._solve(name, tags, xy, strongest, ranged, quality)
        if not (math.isfinite(x) and math.isfinite(y)):
            # ranges from absurd RSS values can overflow: the simple average of the tags is always defined
            quality.append("fallback:sa")
            mean = xy.mean(axis=0)
            x, y, used, used_algorithm = float(mean[0]), float(mean[1]), tags, "sa"
        residual = self._error_estimate(used_algorithm, (x, y), tags, xy, strongest)
        error = residual if math.isfinite(residual) else None
        return LocationEstimate(
            terminal=taglist.terminal,
            seq=taglist.seq,
            time=taglist.time,
            x=x,
            y=y,
            algorithm=name,
            tags_used=tuple(used),
            error_estimate=error,
            hlc=taglist.hlc,
            quality=tuple(quality),
        )

    def _solve(
        self,
        name: str,
        tags: list[str],
        xy: np.ndarray,
        rss: Mapping[str, float | None],
        ranged: list[str],
        quality: list[str],
    ) -> tuple[float, float, list[str], str]:
        positions = xy[None, :, :]
        all_mask = np.ones((1, len(tags)), dtype=bool)
        if name == "sa" or not ranged:
            if name != "sa":
                quality.append("fallback:sa")
            estimate = simple_average_batch(positions, all_mask)[0]
            return float(estimate[0]), float(estimate[1]), tags, "sa"
        index = [tags.index(t) for t in ranged]
        r_xy = xy[index][None, :, :]
        r_rss = np.array([[rss[t] for t in ranged]], dtype=float)
        r_mask = np.ones((1, len(ranged)), dtype=bool)
        if len(ranged) < len(tags):
            quality.append(f"no-rss:{len(tags) - len(ranged)}")
        wa = weighted_average_batch(r_xy, r_rss, r_mask)
        if name == "wa":
            return float(wa[0, 0]), float(wa[0, 1]), ranged, "wa"
        ranges = self._ranges(ranged, r_rss[0])[None, :]
        ml, fell_back = multilateration_batch(r_xy, ranges, r_mask, r_rss)
        if fell_back[0]:
            quality.append("fallback:wa")
            return float(wa[0, 0]), float(wa[0, 1]), ranged, "wa"
        if name == "ml":
            return float(ml[0, 0]), float(ml[0, 1]), ranged, "ml"
        min_distance = self.model_for(ranged[0]).min_distance * self.cm_per_m
        refined = nonlinear_batch(r_xy, ranges, r_mask, wa, min_distance=min_distance)
        return float(refined[0, 0]), float(refined[0, 1]), ranged, "nls"

    def _error_estimate(
        self,
        algorithm: str,
        estimate: tuple[float, float],
        tags: list[str],
        xy: np.ndarray,
        rss: Mapping[str, float | None],
    ) -> float:
        """cm: the RMS range residual for ``ml``/``nls``; the standard error of the tag mean otherwise."""
        offsets = np.hypot(xy[:, 0] - estimate[0], xy[:, 1] - estimate[1])
        if algorithm in ("ml", "nls"):
            values = np.array([np.nan if rss[t] is None else rss[t] for t in tags], dtype=float)
            residual = offsets - self._ranges(tags, values)
            return float(np.sqrt(np.nanmean(residual**2)))
        return float(np.sqrt(np.mean(offsets**2) / len(tags)))
