"""Vectorized estimators: many scans of one object at once.

Input: ``points`` of shape ``(N, R, 2)``, the room position (cm) of the tag each of the
object's ``R`` readers read in each of ``N`` scans, and ``mask`` of shape ``(N, R)``,
True where that reader read a tag (points elsewhere are ignored, NaN allowed).
Reader columns follow the object's reader list. The answers are those of the
per-scan estimators in :mod:`.rigid` and :mod:`.paper`, row by row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import BadBatchError, LayoutError
from .layout import ReaderLayout
from .paper import nominal_sigmas, pair_rules, roles_or_raise

NO_FIX, FIX, SINGLE = 0, 1, 2
"""Values of :attr:`BatchPoses.status`."""

CHUNK_ROWS = 16384


@dataclass(frozen=True, slots=True, eq=False)
class BatchPoses:
    """Per-scan answers as arrays of length N; NaN where there is no value.

    ``status`` is :data:`NO_FIX`, :data:`FIX` or :data:`SINGLE` (single-reader fix);
    ``used`` (N, R) marks the reads the answer rests on; ``rejected`` is the reader
    column a rigid fit left out, or -1.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    sigma_xy: np.ndarray
    sigma_heading: np.ndarray
    status: np.ndarray
    used: np.ndarray
    rejected: np.ndarray

    def __len__(self) -> int:
        return len(self.x)


def _allocate(rows: int, readers: int) -> BatchPoses:
    nan = np.full(rows, np.nan)
    return BatchPoses(
        x=nan.copy(),
        y=nan.copy(),
        heading=nan.copy(),
        sigma_xy=nan.copy(),
        sigma_heading=nan,
        status=np.zeros(rows, dtype=np.int8),
        used=np.zeros((rows, readers), dtype=bool),
        rejected=np.full(rows, -1, dtype=np.int64),
    )


def _check_shapes(layout: ReaderLayout, points: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    readers = len(layout)
    if points.ndim != 3 or points.shape[1:] != (readers, 2):
        raise BadBatchError(f"points must have shape (N, {readers}, 2) for {layout.object_id!r}, got {points.shape}")
    if mask.shape != points.shape[:2]:
        raise BadBatchError(f"mask must have shape {points.shape[:2]}, got {mask.shape}")
    return points, mask


def _clean(points: np.ndarray, mask: np.ndarray, start: int) -> np.ndarray:
    """Zero the points of readers that did not read; a read point must be finite."""
    finite = np.isfinite(points).all(axis=2)
    bad = mask & ~finite
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise BadBatchError(f"points[{start + row}, {col}] is not finite but masked as read")
    return np.where(mask[..., None], points, 0.0)


# ---------------------------------------------------------------- rigid


def _fit(offsets: np.ndarray, px: np.ndarray, py: np.ndarray, w: np.ndarray):  # type: ignore[no-untyped-def]
    """Rigid fits of one offset set onto many masked point sets.

    Arrays are reader-major, shape (R, M) (sums over a short leading axis are row
    additions, far cheaper than reductions over a short trailing one); ``w`` holds
    0/1 weights. Residuals come back squared, shape (R, M).
    """
    count = w.sum(axis=0)
    safe = np.where(count > 0, count, 1.0)
    ox = offsets[:, 0][:, None]
    oy = offsets[:, 1][:, None]
    oxm = (w * ox).sum(axis=0) / safe
    oym = (w * oy).sum(axis=0) / safe
    pxm = (w * px).sum(axis=0) / safe
    pym = (w * py).sum(axis=0) / safe
    ax = ox - oxm
    ay = oy - oym
    bx = px - pxm
    by = py - pym
    wax, way = w * ax, w * ay
    dot = (wax * bx + way * by).sum(axis=0)
    cross = (wax * by - way * bx).sum(axis=0)
    spread = (wax * ax + way * ay).sum(axis=0)
    theta = np.arctan2(cross, dot)
    c, s = np.cos(theta), np.sin(theta)
    rx = c * ax - s * ay - bx
    ry = s * ax + c * ay - by
    squared = (rx * rx + ry * ry) * w
    tx = pxm - (c * oxm - s * oym)
    ty = pym - (s * oxm + c * oym)
    return theta, tx, ty, squared, spread


def rigid_batch(
    layout: ReaderLayout, points: np.ndarray, mask: np.ndarray, *, sigma_q: float, tolerance: float
) -> BatchPoses:
    """:func:`~.rigid.solve_rigid` over many scans."""
    points, mask = _check_shapes(layout, points, mask)
    out = _allocate(len(mask), len(layout))
    for start in range(0, len(mask), CHUNK_ROWS):
        stop = min(start + CHUNK_ROWS, len(mask))
        chunk = _clean(points[start:stop], mask[start:stop], start)
        _rigid_chunk(layout, chunk, mask[start:stop], sigma_q, tolerance, out, start)
    return out


def _rigid_chunk(
    layout: ReaderLayout,
    points: np.ndarray,
    mask: np.ndarray,
    sigma_q: float,
    tolerance: float,
    out: BatchPoses,
    start: int,
) -> None:
    offsets = layout.offsets_array
    readers = len(layout)
    w = np.ascontiguousarray(mask.T, dtype=np.float64)
    px = np.ascontiguousarray(points[..., 0].T)
    py = np.ascontiguousarray(points[..., 1].T)
    n = mask.sum(axis=1)
    limit = tolerance * tolerance
    theta, tx, ty, squared, spread = _fit(offsets, px, py, w)
    ok = (n >= 2) & (squared.max(axis=0) <= limit)
    rss = squared.sum(axis=0)
    used = mask & ok[:, None]
    rejected = np.full(len(n), -1, dtype=np.int64)

    retry = np.nonzero((n >= 3) & ~ok)[0]
    if retry.size:
        w_r, px_r, py_r, n_r = w[:, retry], px[:, retry], py[:, retry], n[retry]
        sub_rss = np.full((readers, retry.size), np.inf)
        fits = []
        for k in range(readers):
            w_k = w_r.copy()
            w_k[k] = 0.0
            fit_k = _fit(offsets, px_r, py_r, w_k)
            squared_k = fit_k[3]
            passes = (w_r[k] > 0) & (squared_k.max(axis=0) <= limit)
            sub_rss[k, passes] = squared_k[:, passes].sum(axis=0)
            fits.append(fit_k)
        passing = np.isfinite(sub_rss).sum(axis=0)
        best = np.argmin(sub_rss, axis=0)
        accept = (passing >= 1) & ((n_r >= 4) | (passing == 1))
        rows = retry[accept]
        pick = best[accept]
        sel = np.nonzero(accept)[0]
        theta[rows] = np.choose(pick, [f[0][sel] for f in fits])
        tx[rows] = np.choose(pick, [f[1][sel] for f in fits])
        ty[rows] = np.choose(pick, [f[2][sel] for f in fits])
        spread[rows] = np.choose(pick, [f[4][sel] for f in fits])
        rss[rows] = sub_rss[pick, sel]
        n = n.copy()
        n[rows] -= 1
        ok[rows] = True
        used[rows] = mask[rows]
        used[rows, pick] = False
        rejected[rows] = pick

    fix = ok
    dof = np.maximum(2 * n - 3, 1)
    s = np.maximum(sigma_q, np.sqrt(rss / dof))
    n_safe = np.maximum(n, 1)
    has_heading = fix & (spread >= 1e-12)
    lever = np.sqrt(np.where(has_heading, spread, 1.0))
    span = slice(start, start + len(n))
    out.x[span] = np.where(fix, tx, np.nan)
    out.y[span] = np.where(fix, ty, np.nan)
    out.heading[span] = np.where(has_heading, (np.degrees(theta) + layout.front_deg) % 360.0, np.nan)
    out.sigma_xy[span] = np.where(fix, np.where(has_heading, s, sigma_q) * np.sqrt(2 / n_safe), np.nan)
    out.sigma_heading[span] = np.where(has_heading, np.degrees(s / lever), np.nan)
    out.status[span] = np.where(fix, FIX, NO_FIX)
    out.used[span] = used
    out.rejected[span] = rejected

    single = np.nonzero(mask.sum(axis=1) == 1)[0]
    if single.size:
        col = np.argmax(mask[single], axis=1)
        rows = single + start
        out.x[rows] = px[col, single]
        out.y[rows] = py[col, single]
        out.sigma_xy[rows] = np.sqrt((offsets[col] ** 2).sum(axis=1) + 2 * sigma_q**2)
        out.status[rows] = SINGLE
        out.used[rows] = mask[single]


# ---------------------------------------------------------------- paper


def paper_batch(layout: ReaderLayout, points: np.ndarray, mask: np.ndarray, *, sigma_q: float) -> BatchPoses:
    """:func:`~.paper.solve_paper` over many scans."""
    roles = roles_or_raise(layout)
    points, mask = _check_shapes(layout, points, mask)
    extra = [i for i in range(len(layout)) if i not in roles]
    if extra and mask[:, extra].any():
        names = ", ".join(layout.reader_ids[i] for i in extra)
        raise LayoutError(f"the paper estimator uses corner readers only, not {names}")
    out = _allocate(len(mask), len(layout))
    table_xy, table_heading = _nominal_tables(layout, roles, sigma_q)
    for start in range(0, len(mask), CHUNK_ROWS):
        stop = min(start + CHUNK_ROWS, len(mask))
        chunk = _clean(points[start:stop], mask[start:stop], start)
        _paper_chunk(layout, roles, chunk, mask[start:stop], table_xy, table_heading, out, start)
    return out


def _nominal_tables(
    layout: ReaderLayout, roles: tuple[int, int, int, int], sigma_q: float
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's nominal sigmas for each of the 16 patterns of corners that read (bit r = corner R(r+1))."""
    table_xy = np.full(16, np.nan)
    table_heading = np.full(16, np.nan)
    for code in range(1, 16):
        present = frozenset(r for r in range(4) if code >> r & 1)
        if all(roles[r] >= 0 for r in present):
            sxy, sh = nominal_sigmas(layout, present, sigma_q)
            table_xy[code] = sxy
            table_heading[code] = np.nan if sh is None else sh
    return table_xy, table_heading


def _paper_chunk(
    layout: ReaderLayout,
    roles: tuple[int, int, int, int],
    points: np.ndarray,
    mask: np.ndarray,
    table_xy: np.ndarray,
    table_heading: np.ndarray,
    out: BatchPoses,
    start: int,
) -> None:
    rows = len(mask)
    n = mask.sum(axis=1)
    have = np.zeros((rows, 4), dtype=bool)
    px = np.zeros((rows, 4))
    py = np.zeros((rows, 4))
    for role, col in enumerate(roles):
        if col >= 0:
            have[:, role] = mask[:, col]
            px[:, role] = points[:, col, 0]
            py[:, role] = points[:, col, 1]
    n_safe = np.maximum(n, 1)
    x = px.sum(axis=1) / n_safe
    y = py.sum(axis=1) / n_safe
    heading = np.full(rows, np.nan)
    chosen = np.full(rows, -1, dtype=np.int64)
    a, b = layout.a, layout.b
    for j, rule in enumerate(pair_rules(a, b)):
        take = np.nonzero(have[:, rule.head] & have[:, rule.tail] & (chosen < 0))[0]
        if not take.size:
            continue
        chosen[take] = j
        dx = px[take, rule.head] - px[take, rule.tail]
        dy = py[take, rule.head] - py[take, rule.tail]
        heading[take] = (np.degrees(np.arctan2(dy, dx)) + rule.turn_deg) % 360.0
        pair = take[n[take] == 2]
        if not pair.size:
            continue
        hx, hy = px[pair, rule.head], py[pair, rule.head]
        tx, ty = px[pair, rule.tail], py[pair, rule.tail]
        if not rule.along:
            x[pair] = tx + (hx - tx) / 2
            y[pair] = ty + (hy - ty) / 2
            continue
        dx, dy = hx - tx, hy - ty
        length = np.hypot(dx, dy)
        degenerate = length < 1e-12
        length = np.where(degenerate, 1.0, length)
        ux, uy = dx / length, dy / length
        phi = math.radians(rule.perpendicular_deg)
        cos, sin = math.cos(phi), math.sin(phi)
        vx, vy = ux * cos - uy * sin, ux * sin + uy * cos
        along, across = (a, b) if rule.along == "a" else (b, a)
        bx, by = (hx, hy) if rule.base == rule.head else (tx, ty)
        x[pair] = np.where(degenerate, tx, bx + ux * along / 2 + vx * across / 2)
        y[pair] = np.where(degenerate, ty, by + uy * along / 2 + vy * across / 2)
    pattern = (have * (1 << np.arange(4))).sum(axis=1)
    fix = n > 0
    span = slice(start, start + rows)
    out.x[span] = np.where(fix, x, np.nan)
    out.y[span] = np.where(fix, y, np.nan)
    out.heading[span] = heading
    out.sigma_xy[span] = np.where(fix, table_xy[pattern], np.nan)
    out.sigma_heading[span] = table_heading[pattern]
    out.status[span] = np.where(n == 1, SINGLE, np.where(fix, FIX, NO_FIX))
    out.used[span] = mask
