"""The positioning algorithms of the interference paper, in batch form over masked arrays.

Every function takes ``positions`` of shape ``(B, K, 2)`` (K candidate tags for each of B
terminals, in any length unit), a boolean ``mask`` of shape ``(B, K)`` saying which candidates
were detected, and per-tag RSS (dBm) or ranges of shape ``(B, K)``. Rows with no detected tag
give NaN. The single-terminal helpers at the end wrap the batch forms with ``B = 1``.

- ``sa``: simple average of the detected tags' coordinates (eq. 4).
- ``wa``: average weighted by ``w = 1 / |RSS|`` (eq. 5).
- ``ml``: multilateration by linearized least squares (eq. 6-9): the reference equation is
  subtracted from the others and ``(A^T A)^-1 A^T b`` solved; with fewer than three tags or a
  singular ``A^T A`` (collinear tags) it falls back to ``wa``.
- ``nls``: a Levenberg-Marquardt refinement of the log-range residuals, which is the
  maximum-likelihood estimate under log-normal fading; it starts from ``wa``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import numpy.typing as npt

from .errors import UnknownAlgorithmError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Algorithm = Literal["sa", "wa", "ml", "nls"]
ALGORITHMS: tuple[Algorithm, ...] = ("sa", "wa", "ml", "nls")

MIN_ABS_RSS = 1e-3
"""|RSS| below this (dBm) is clamped so that a weight 1/|RSS| stays finite."""
SINGULAR_TOLERANCE = 1e-9
"""``det(A^T A)`` at or below this fraction of ``trace(A^T A)^2`` counts as singular."""


def check_algorithm(name: str) -> Algorithm:
    """``name`` as an :data:`Algorithm`, or :class:`UnknownAlgorithmError` listing the known ones."""
    if name not in ALGORITHMS:
        raise UnknownAlgorithmError(f"unknown positioning algorithm {name!r} (known: {', '.join(ALGORITHMS)})")
    return name


def _masked_mean(positions: FloatArray, weights: FloatArray) -> FloatArray:
    total = weights.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (positions * weights[..., None]).sum(axis=1) / total[:, None]


def simple_average_batch(positions: FloatArray, mask: BoolArray) -> FloatArray:
    """Eq. 4: the mean of the detected tags' coordinates, shape ``(B, 2)``."""
    return _masked_mean(positions, mask.astype(float))


def rss_weights(rss: FloatArray, mask: BoolArray) -> FloatArray:
    """The weights ``1 / |RSS|`` of eq. 5, zero where a tag was not detected."""
    magnitude = np.maximum(np.abs(np.nan_to_num(rss, nan=np.inf)), MIN_ABS_RSS)
    return np.where(mask, 1.0 / magnitude, 0.0)


def weighted_average_batch(positions: FloatArray, rss: FloatArray, mask: BoolArray) -> FloatArray:
    """Eq. 5: the detected tags' coordinates weighted by ``1 / |RSS|``, shape ``(B, 2)``."""
    return _masked_mean(positions, rss_weights(rss, mask))


def multilateration_batch(
    positions: FloatArray,
    ranges: FloatArray,
    mask: BoolArray,
    rss: FloatArray | None = None,
) -> tuple[FloatArray, BoolArray]:
    """Eq. 6-9 by linearized least squares; returns ``(estimates (B, 2), fell_back (B,))``.

    The paper subtracts the last equation; the order of a tag list carries no meaning, so the
    equation of the nearest tag (the shortest range, whose absolute error is the smallest under
    log-normal fading) is the one subtracted. Rows with fewer than three tags or a singular
    ``A^T A`` get the weighted average (or the simple average when ``rss`` is not given).
    """
    ranges = np.where(mask, ranges, np.inf)
    reference = np.argmin(ranges, axis=1)
    rows = np.arange(positions.shape[0])
    ref_xy = positions[rows, reference]
    ref_d = ranges[rows, reference]
    rel = positions - ref_xy[:, None, :]
    use = mask.copy()
    use[rows, reference] = False
    finite_ranges = np.where(use, ranges, 0.0)
    ax = 2.0 * rel[..., 0]
    ay = 2.0 * rel[..., 1]
    b = (
        rel[..., 0] ** 2
        + rel[..., 1] ** 2
        - finite_ranges**2
        + (np.where(np.isfinite(ref_d), ref_d, 0.0) ** 2)[:, None]
    )
    w = use.astype(float)
    sxx = (w * ax * ax).sum(axis=1)
    sxy = (w * ax * ay).sum(axis=1)
    syy = (w * ay * ay).sum(axis=1)
    bx = (w * ax * b).sum(axis=1)
    by = (w * ay * b).sum(axis=1)
    det = sxx * syy - sxy * sxy
    count = mask.sum(axis=1)
    singular = (count < 3) | (det <= SINGULAR_TOLERANCE * (sxx + syy) ** 2)
    safe_det = np.where(singular, 1.0, det)
    x = (syy * bx - sxy * by) / safe_det
    y = (sxx * by - sxy * bx) / safe_det
    estimates = np.stack([x, y], axis=1) + ref_xy
    if singular.any():
        fallback = (
            weighted_average_batch(positions, rss, mask) if rss is not None else simple_average_batch(positions, mask)
        )
        estimates = np.where(singular[:, None], fallback, estimates)
    return estimates, singular


def _log_range_cost(
    estimate: FloatArray, positions: FloatArray, log_ranges: FloatArray, weights: FloatArray, min_distance: float
) -> FloatArray:
    diff = estimate[:, None, :] - positions
    dist = np.maximum(np.hypot(diff[..., 0], diff[..., 1]), min_distance)
    residual = np.log(dist) - log_ranges
    return (weights * residual * residual).sum(axis=1)


def nonlinear_batch(
    positions: FloatArray,
    ranges: FloatArray,
    mask: BoolArray,
    start: FloatArray,
    *,
    min_distance: float,
    iterations: int = 12,
) -> FloatArray:
    """Levenberg-Marquardt on ``log |p - t_k| - log d_k`` from ``start``; rows with < 3 tags keep ``start``."""
    weights = mask.astype(float)
    log_ranges = np.log(np.maximum(np.where(mask, ranges, 1.0), min_distance))
    estimate = start.copy()
    active = (mask.sum(axis=1) >= 3) & np.isfinite(start).all(axis=1)
    estimate[~active] = start[~active]
    if not active.any():
        return estimate
    p = estimate[active]
    pos = positions[active]
    lr = log_ranges[active]
    wt = weights[active]
    damping = np.full(p.shape[0], 1e-3)
    cost = _log_range_cost(p, pos, lr, wt, min_distance)
    for _ in range(iterations):
        diff = p[:, None, :] - pos
        dist2 = np.maximum(diff[..., 0] ** 2 + diff[..., 1] ** 2, min_distance**2)
        residual = 0.5 * np.log(dist2) - lr
        jx = wt * diff[..., 0] / dist2
        jy = wt * diff[..., 1] / dist2
        hxx = (jx * diff[..., 0] / dist2).sum(axis=1)
        hxy = (jx * diff[..., 1] / dist2).sum(axis=1)
        hyy = (jy * diff[..., 1] / dist2).sum(axis=1)
        gx = (jx * residual).sum(axis=1)
        gy = (jy * residual).sum(axis=1)
        scale = damping * (hxx + hyy + 1e-12)
        axx = hxx + scale
        ayy = hyy + scale
        det = axx * ayy - hxy * hxy
        det = np.where(np.abs(det) < 1e-300, 1e-300, det)
        step = -np.stack([(ayy * gx - hxy * gy) / det, (axx * gy - hxy * gx) / det], axis=1)
        candidate = p + step
        new_cost = _log_range_cost(candidate, pos, lr, wt, min_distance)
        better = new_cost < cost
        p = np.where(better[:, None], candidate, p)
        cost = np.where(better, new_cost, cost)
        damping = np.where(better, damping * 0.3, damping * 10.0)
    estimate[active] = p
    return estimate


# ---------------------------------------------------------------- processing cost (fig. 5)


def flops(algorithm: str, tags: npt.ArrayLike, *, iterations: int = 12) -> FloatArray:
    """Floating-point operations of one estimate from ``tags`` detected tags.

    ``sa`` and ``wa`` are the paper's own counts (2n additions and 2 divisions; 4n additions,
    2n multiplications and 2 divisions). ``ml`` and ``nls`` count the operations of the
    implementations above (ranges from RSS, the 2x2 normal equations, their solution), which
    grow linearly with n: the normal equations of eq. 9 are always 2x2.
    """
    n = np.asarray(tags, dtype=float)
    name = check_algorithm(algorithm)
    if name == "sa":
        cost = 2 * n + 2
    elif name == "wa":
        cost = 6 * n + 2
    elif name == "ml":
        cost = np.where(n >= 3, 4 * n + 20 * (n - 1) + 14, 6 * n + 2 + 4 * n)
    else:
        cost = 6 * n + 2 + 5 * n + iterations * (27 * n + 15)
        cost = np.where(n >= 3, cost, 6 * n + 2)
    return np.where(n > 0, cost, 0.0)


# ---------------------------------------------------------------- single terminal


def _as_batch(points: Sequence[tuple[float, float]] | FloatArray) -> FloatArray:
    array = np.asarray(points, dtype=float).reshape(1, -1, 2)
    return array


def _single(estimate: FloatArray) -> tuple[float, float]:
    x, y = estimate[0]
    return float(x), float(y)


def simple_average(points: Sequence[tuple[float, float]] | FloatArray) -> tuple[float, float]:
    """Eq. 4 for one terminal."""
    positions = _as_batch(points)
    return _single(simple_average_batch(positions, np.ones(positions.shape[:2], dtype=bool)))


def weighted_average(points: Sequence[tuple[float, float]] | FloatArray, rss: Sequence[float]) -> tuple[float, float]:
    """Eq. 5 for one terminal."""
    positions = _as_batch(points)
    mask = np.ones(positions.shape[:2], dtype=bool)
    return _single(weighted_average_batch(positions, np.asarray(rss, dtype=float).reshape(1, -1), mask))


def multilateration(
    points: Sequence[tuple[float, float]] | FloatArray,
    ranges: Sequence[float],
    rss: Sequence[float] | None = None,
) -> tuple[tuple[float, float], bool]:
    """Eq. 6-9 for one terminal: ``((x, y), fell_back)``."""
    positions = _as_batch(points)
    mask = np.ones(positions.shape[:2], dtype=bool)
    rss_array = None if rss is None else np.asarray(rss, dtype=float).reshape(1, -1)
    estimate, fell_back = multilateration_batch(
        positions, np.asarray(ranges, dtype=float).reshape(1, -1), mask, rss_array
    )
    return _single(estimate), bool(fell_back[0])


def nonlinear(
    points: Sequence[tuple[float, float]] | FloatArray,
    ranges: Sequence[float],
    start: tuple[float, float],
    *,
    min_distance: float,
    iterations: int = 12,
) -> tuple[float, float]:
    """The log-range refinement for one terminal, from ``start``."""
    positions = _as_batch(points)
    mask = np.ones(positions.shape[:2], dtype=bool)
    estimate = nonlinear_batch(
        positions,
        np.asarray(ranges, dtype=float).reshape(1, -1),
        mask,
        np.asarray([start], dtype=float),
        min_distance=min_distance,
        iterations=iterations,
    )
    return _single(estimate)
