"""Monte-Carlo simulator of reader-carrying terminals over a square tag grid (the interference paper, Sec. 3-5).

Vectorized numpy over runs x users x candidate tags, seedable. Lengths are metres.
One run places ``users`` terminals uniformly in the L x W area and lets every reader scan once:

- each reader scans with probability ``p_scan ~ U(beta, 1)``; only scanning users are localized;
- the read range in direction theta is ``Rmax * (1 - doi * s(theta))`` with ``s`` a random profile
  in [0, 1] that changes by at most 1 per degree: the range lies between ``(1 - doi) Rmax`` and
  ``Rmax`` and varies by at most ``doi * Rmax`` per degree (the degree of irregularity);
- reader-to-reader interference (eq. 13-14): the scanning readers' carriers, one-way path loss with
  exponent N/2 and ``reader_isolation_db`` of channel separation, shrink each range to the largest
  distance where the tag's backscatter still beats the interference by ``sir_threshold_db``;
- log-normal fading ``X ~ N(0, sigma^2)`` on every link: a tag is in range when its apparent
  distance ``d * 10^(X / 10N)`` is within the range, and its RSS is ``Pt - PL(d) - X`` (eq. 1-2);
- material interference: tag t is missed with probability ``p_t ~ U(0, alpha)`` (drawn per run);
- reader collisions (eq. 11-12): two scanning readers closer than ``2 Rmax`` collide, and the tags
  in their common zone are read by neither (the probability of both scanning is p_i * p_j).

The detected tags feed SA, WA, ML and NLS in :mod:`roomsense.protocol.location.algorithms`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from roomsense.agents.runtime import SimulationError
from roomsense.protocol.location.algorithms import (
    flops,
    multilateration_batch,
    nonlinear_batch,
    simple_average_batch,
    weighted_average_batch,
)
from roomsense.protocol.location.pathloss import PathLossModel
from roomsense.protocol.location.readermodel import DEGREES, irregularity_profile
from roomsense.protocol.location.timing import AlohaParams, tag_reading_time

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
MAX_BATCH_CELLS = 1_500_000
"""Upper bound on runs x users x candidate tags held in memory at once."""


@dataclass(frozen=True)
class SimParams:
    """Table 2 of the paper; defaults are its single-user defaults (delta = 2 m, Rmax = 5 m)."""

    length: float = 50.0
    width: float = 50.0
    spacing: float = 2.0
    users: int = 1
    read_range: float = 5.0
    fading_var_db: float = 3.3
    doi: float = 0.3
    miss: float = 0.1
    scan_low: float = 1.0
    path_loss: PathLossModel = field(default_factory=PathLossModel)
    reader_pl0_db: float = 20.0
    reader_isolation_db: float = 64.0
    sir_threshold_db: float = 10.0
    collisions: bool = True
    reader_interference: bool = True
    aloha: AlohaParams = field(default_factory=AlohaParams)

    def __post_init__(self) -> None:
        checks = (
            ("length", self.length > 0),
            ("width", self.width > 0),
            ("spacing", self.spacing > 0),
            ("users", self.users >= 1),
            ("read_range", self.read_range > 0),
            ("fading_var_db", self.fading_var_db >= 0),
            ("doi", 0 <= self.doi < 1),
            ("miss", 0 <= self.miss <= 1),
            ("scan_low", 0 <= self.scan_low <= 1),
        )
        for name, ok in checks:
            if not ok:
                raise SimulationError(f"simulation parameter {name} = {getattr(self, name)!r} is out of range")

    @property
    def fading_sigma_db(self) -> float:
        return math.sqrt(self.fading_var_db)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """Tags along x and along y (the grid starts at the area's corner)."""
        return (
            math.floor(self.length / self.spacing + 1e-9) + 1,
            math.floor(self.width / self.spacing + 1e-9) + 1,
        )

    def window_half_width(self) -> int:
        """Candidate tags per axis around a reader: the read range stretched by 3 sigma of fading."""
        stretch = 10 ** (3 * self.fading_sigma_db / (10 * self.path_loss.exponent))
        return math.ceil(self.read_range * stretch / self.spacing) + 1

    def with_(self, **changes: object) -> SimParams:
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class SimResult:
    """Per (run, user): localized or not, tags detected, and each algorithm's error (NaN if not localized)."""

    localized: BoolArray
    tags: npt.NDArray[np.int64]
    errors: dict[str, FloatArray]

    @classmethod
    def concat(cls, parts: Sequence[SimResult]) -> SimResult:
        return cls(
            localized=np.concatenate([p.localized for p in parts]),
            tags=np.concatenate([p.tags for p in parts]),
            errors={name: np.concatenate([p.errors[name] for p in parts]) for name in parts[0].errors},
        )

    def mle(self, algorithm: str) -> float:
        """Eq. 15 over every localized user of every run (metres)."""
        values = self.errors[algorithm][self.localized]
        return float(values.mean()) if values.size else math.nan

    def localized_fraction(self) -> float:
        return float(self.localized.mean())

    def mean_tags(self) -> float:
        return float(self.tags[self.localized].mean()) if self.localized.any() else 0.0

    def mean_flops(self, algorithm: str) -> float:
        n = self.tags[self.localized]
        return float(flops(algorithm, n).mean()) if n.size else 0.0

    def mean_reading_time(self, variant: str, aloha: AlohaParams = AlohaParams()) -> float:
        """Mean T_TR (eq. 10) in seconds over the localized users."""
        n = self.tags[self.localized]
        return float(tag_reading_time(n, variant, aloha).mean()) if n.size else 0.0  # type: ignore[arg-type]


def interference_limited_range(params: SimParams, interference_mw: FloatArray) -> FloatArray:
    """Eq. 13-14: the largest distance in [0, Rmax] where SIR(d) >= TH for the summed interference."""
    pl = params.path_loss
    with np.errstate(divide="ignore"):
        interference_dbm = 10.0 * np.log10(interference_mw)
    budget = pl.tx_power_dbm - pl.pl0_db - params.sir_threshold_db - interference_dbm
    limited = pl.d0 * 10.0 ** (budget / (10.0 * pl.exponent))
    return np.minimum(params.read_range, limited)


def reader_interference_mw(params: SimParams, distance: FloatArray) -> FloatArray:
    """The power (mW) a reader's carrier puts into another reader's receiver at ``distance`` metres."""
    pl = params.path_loss
    d = np.maximum(distance, pl.min_distance)
    one_way = params.reader_pl0_db + 10.0 * (pl.exponent / 2.0) * np.log10(d / pl.d0)
    return 10.0 ** ((pl.tx_power_dbm - one_way - params.reader_isolation_db) / 10.0)


# ---------------------------------------------------------------- the Monte-Carlo core


def _window(params: SimParams) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    m = params.window_half_width()
    offsets = np.arange(-m, m + 1)
    ox, oy = np.meshgrid(offsets, offsets, indexing="ij")
    return ox.ravel(), oy.ravel()


def _drop_collided(
    params: SimParams,
    users: FloatArray,
    active: BoolArray,
    centres: FloatArray,
    offsets: FloatArray,
    detected: BoolArray,
) -> BoolArray:
    """``detected`` without the tags lost to reader collisions (eq. 11-12).

    Two scanning readers closer than ``2 Rmax`` collide; a tag of reader i within ``Rmax`` of a reader
    it collides with is lost. Only tags detected so far are tested against only the colliding readers,
    so the cost is (tags read) x (colliding neighbours), not the whole candidate window.
    ``centres`` ``(runs, users, 2)`` is the grid point each window is centred on and ``offsets``
    ``(K, 2)`` the window's offsets, so candidate k of a user lies at ``centre + offsets[k]``.
    """
    runs, count = users.shape[:2]
    if count < 2:
        return detected
    delta = users[:, :, None, :] - users[:, None, :, :]
    reach = 2 * params.read_range
    colliding = (delta[..., 0] ** 2 + delta[..., 1] ** 2 < reach * reach) & active[:, :, None] & active[:, None, :]
    colliding &= ~np.eye(count, dtype=bool)[None]
    run_idx, user_idx, other_idx = np.nonzero(colliding)
    if run_idx.size == 0:
        return detected
    rows = runs * count
    pair_row = run_idx * count + user_idx  # sorted, as np.nonzero walks in C order
    pair_count = np.bincount(pair_row, minlength=rows)
    pair_start = np.concatenate([[0], np.cumsum(pair_count)[:-1]])
    flat = detected.reshape(rows, -1)
    entry_row, entry_k = np.nonzero(flat & (pair_count > 0)[:, None])
    if entry_row.size == 0:
        return detected
    per_entry = pair_count[entry_row]
    entry_of = np.repeat(np.arange(entry_row.size), per_entry)
    first = np.concatenate([[0], np.cumsum(per_entry)[:-1]])
    pair = pair_start[entry_row][entry_of] + (np.arange(entry_of.size) - first[entry_of])
    tag_xy = centres.reshape(rows, 2)[entry_row[entry_of]] + offsets[entry_k[entry_of]]
    other_xy = users[run_idx[pair], other_idx[pair]]
    d2 = ((tag_xy - other_xy) ** 2).sum(axis=1)
    lost = np.bincount(entry_of, weights=d2 <= params.read_range**2, minlength=entry_row.size) > 0
    result = flat.copy()
    result[entry_row[lost], entry_k[lost]] = False
    return result.reshape(detected.shape)


@dataclass(frozen=True)
class Detections:
    """What every reader of a batch read: ``(B, K)`` candidates per (run, user) row, and the truth."""

    positions: FloatArray
    mask: BoolArray
    rss: FloatArray
    truth: FloatArray


def detect(params: SimParams, runs: int, rng: np.random.Generator) -> Detections:
    """Place the users of ``runs`` runs and let every reader scan once (all interference models applied).

    The result is packed: each row holds the tags its reader read first, cut to the longest row.
    """
    nx, ny = params.grid_shape
    u = params.users
    users = np.stack(
        [rng.uniform(0, params.length, size=(runs, u)), rng.uniform(0, params.width, size=(runs, u))], axis=-1
    )
    p_scan = rng.uniform(params.scan_low, 1.0, size=(runs, u))
    active = rng.random((runs, u)) < p_scan
    if params.scan_low >= 1.0:
        active[:] = True

    ox, oy = _window(params)
    cx = np.rint(users[..., 0] / params.spacing).astype(np.int64)
    cy = np.rint(users[..., 1] / params.spacing).astype(np.int64)
    ix = cx[..., None] + ox
    iy = cy[..., None] + oy
    valid = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    ix_c = np.clip(ix, 0, nx - 1)
    iy_c = np.clip(iy, 0, ny - 1)
    tag_xy = np.stack([ix_c * params.spacing, iy_c * params.spacing], axis=-1).astype(float)
    delta = tag_xy - users[:, :, None, :]
    distance = np.hypot(delta[..., 0], delta[..., 1])
    profile = irregularity_profile(rng, (runs, u))
    limited = np.full((runs, u), params.read_range)
    if params.reader_interference and u > 1:
        pair = users[:, :, None, :] - users[:, None, :, :]
        power = reader_interference_mw(params, np.hypot(pair[..., 0], pair[..., 1]))
        power = power * active[:, None, :]
        power[:, np.arange(u), np.arange(u)] = 0.0
        limited = interference_limited_range(params, power.sum(axis=2))
    fading = rng.normal(0.0, params.fading_sigma_db, size=distance.shape) if params.fading_var_db > 0 else None
    miss_draw = None
    if params.miss > 0:
        p_miss = rng.uniform(0.0, params.miss, size=(runs, nx * ny))
        miss_draw = rng.random(distance.shape)

    # Only candidates that fading could bring within range are worked on further (same draws as a dense pass).
    stretch = 10 ** (3 * params.fading_sigma_db / (10 * params.path_loss.exponent))
    near = valid & active[..., None] & (distance <= params.read_range * stretch)
    r_i, u_i, k_i = np.nonzero(near)
    d = distance[r_i, u_i, k_i]
    dxy = delta[r_i, u_i, k_i]
    degree = np.floor(np.degrees(np.arctan2(dxy[:, 1], dxy[:, 0]))).astype(np.int64) % DEGREES
    reach = np.minimum(params.read_range * (1.0 - params.doi * profile[r_i, u_i, degree]), limited[r_i, u_i])
    x = fading[r_i, u_i, k_i] if fading is not None else np.zeros_like(d)
    keep = d * params.path_loss.range_factor(x) <= reach
    if miss_draw is not None:
        tag_index = ix_c[r_i, u_i, k_i] * ny + iy_c[r_i, u_i, k_i]
        keep &= miss_draw[r_i, u_i, k_i] >= p_miss[r_i, tag_index]
    detected = np.zeros(distance.shape, dtype=bool)
    detected[r_i[keep], u_i[keep], k_i[keep]] = True
    if params.collisions:
        centres = np.stack([cx, cy], axis=-1) * params.spacing
        offsets = np.stack([ox, oy], axis=-1) * params.spacing
        detected = _drop_collided(params, users, active, centres.astype(float), offsets.astype(float), detected)

    b = runs * u
    mask = detected.reshape(b, -1)
    rows, cols = np.nonzero(mask)
    width = max(1, int(mask.sum(axis=1).max(initial=0)))
    slot = (np.cumsum(mask, axis=1) - 1)[rows, cols]
    flat_xy = tag_xy.reshape(b, -1, 2)
    positions = np.zeros((b, width, 2))
    rss = np.full((b, width), -np.inf)
    packed = np.zeros((b, width), dtype=bool)
    positions[rows, slot] = flat_xy[rows, cols]
    fade = fading.reshape(b, -1)[rows, cols] if fading is not None else 0.0
    rss[rows, slot] = params.path_loss.rss(distance.reshape(b, -1)[rows, cols], fade)
    packed[rows, slot] = True
    return Detections(positions, packed, rss, users.reshape(b, 2))


def locate(
    params: SimParams, detections: Detections, algorithms: Sequence[str]
) -> tuple[BoolArray, npt.NDArray[np.int64], dict[str, FloatArray]]:
    """Each algorithm's error per row (NaN where nothing was read), with the localized flags and tag counts."""
    positions, mask, rss_flat, truth = detections.positions, detections.mask, detections.rss, detections.truth
    count = mask.sum(axis=1)
    localized = count > 0
    estimates: dict[str, FloatArray] = {}
    wa = None
    if {"wa", "ml", "nls"} & set(algorithms):
        wa = weighted_average_batch(positions, rss_flat, mask)
    if "sa" in algorithms:
        estimates["sa"] = simple_average_batch(positions, mask)
    if "wa" in algorithms:
        estimates["wa"] = wa  # type: ignore[assignment]
    if {"ml", "nls"} & set(algorithms):
        ranges = params.path_loss.distance(rss_flat)
        ml, _ = multilateration_batch(positions, ranges, mask, rss_flat)
        if "ml" in algorithms:
            estimates["ml"] = ml
        if "nls" in algorithms:
            estimates["nls"] = nonlinear_batch(
                positions,
                ranges,
                mask,
                wa,  # type: ignore[arg-type]  # set above whenever "nls" is asked for
                min_distance=params.path_loss.min_distance,
            )
    errors = {
        name: np.where(localized, np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1]), np.nan)
        for name, est in estimates.items()
    }
    return localized, count, errors


def simulate(
    params: SimParams,
    runs: int,
    *,
    seed: int | np.random.Generator | None = 0,
    algorithms: Sequence[str] = ("sa", "wa", "ml"),
) -> SimResult:
    """``runs`` independent runs of ``params``; the same seed gives the same result."""
    if runs < 1:
        raise SimulationError(f"runs must be >= 1, got {runs}")
    unknown = set(algorithms) - {"sa", "wa", "ml", "nls"}
    if unknown:
        raise SimulationError(f"unknown algorithms {sorted(unknown)} (known: sa, wa, ml, nls)")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    cells = params.users * ((2 * params.window_half_width() + 1) ** 2 + DEGREES)
    per_batch = max(1, MAX_BATCH_CELLS // cells)
    localized, tags = [], []
    errors: dict[str, list[FloatArray]] = {name: [] for name in algorithms}
    done = 0
    while done < runs:
        n = min(per_batch, runs - done)
        loc, count, err = locate(params, detect(params, n, rng), algorithms)
        localized.append(loc)
        tags.append(count)
        for name in algorithms:
            errors[name].append(err[name])
        done += n
    return SimResult(
        localized=np.concatenate(localized),
        tags=np.concatenate(tags),
        errors={name: np.concatenate(parts) for name, parts in errors.items()},
    )


# ---------------------------------------------------------------- one reader over arbitrary tags
