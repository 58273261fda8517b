"""Time response of a tag-grid positioning system: Aloha tag reading and the mean localization time.

Eq. 10 of the interference paper: ``T_TR = n * (s * (1 + (e^(x G) - 1) * a) + 1 / (n * lambda))``
with the offered load ``G = n * lambda * s`` and ``a = (K + 1) / 2`` slots. ``e^(x G)`` is the mean
number of attempts before a tag is read: ``e^(2G)`` for pure Aloha, whose vulnerable period is
two slots, and ``e^G`` for slotted Aloha. (The paper's text assigns x the other way round, but
its Fig. 4 and its remark that slotted Aloha is faster follow the classic exponents used here.)

The MLT (eq. 16-17) adds the WLAN transfer of the TagList (96 bits per tag) and of the
LocationEstimate, each with the 802.11b mean contention delay and the propagation delay, and
the processing time of the algorithm (its flops at a given processor speed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
AlohaVariant = Literal["pure", "slotted"]
ALOHA_EXPONENT: dict[str, float] = {"pure": 2.0, "slotted": 1.0}


@dataclass(frozen=True, slots=True)
class AlohaParams:
    """Table 2: tag response rate lambda (1/s), K retransmission slots, slot duration s (s)."""

    rate: float = 30.0
    slots: int = 5
    slot_s: float = 96 / 106e3


def tag_reading_time(tags: npt.ArrayLike, variant: AlohaVariant, params: AlohaParams = AlohaParams()) -> FloatArray:
    """T_TR (eq. 10) in seconds for ``tags`` energized tags; zero tags take zero time."""
    if variant not in ALOHA_EXPONENT:
        raise ValueError(f"unknown Aloha variant {variant!r} (known: pure, slotted)")
    n = np.asarray(tags, dtype=float)
    x = ALOHA_EXPONENT[variant]
    s = params.slot_s
    load = n * params.rate * s
    a = (params.slots + 1) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        per_tag = s * (1.0 + (np.exp(x * load) - 1.0) * a) + 1.0 / (n * params.rate)
        total = n * per_tag
    return np.where(n > 0, total, 0.0)


@dataclass(frozen=True, slots=True)
class WlanParams:
    """Section 5.1: 802.11b at 2 Mb/s, slot 20 us, CW 31..1023, propagation delay 1 us."""

    rate_bps: float = 2e6
    slot_s: float = 20e-6
    cw_min: int = 31
    cw_max: int = 1023
    propagation_s: float = 1e-6
    tag_id_bits: int = 96
    estimate_bits: int = 96 + 2 * 32

    @property
    def collision_delay_s(self) -> float:
        """Eq. 17: ``(CW_max - CW_min) / 2 * t_s`` (9.9 ms, the paper's 10 ms)."""
        return (self.cw_max - self.cw_min) / 2.0 * self.slot_s


def taglist_transfer_time(tags: npt.ArrayLike, wlan: WlanParams = WlanParams()) -> FloatArray:
    """T_R-S: transmission (eq. 16: 48 us per tag at 2 Mb/s) + contention + propagation, seconds."""
    n = np.asarray(tags, dtype=float)
    return wlan.tag_id_bits * n / wlan.rate_bps + wlan.collision_delay_s + wlan.propagation_s


def estimate_transfer_time(wlan: WlanParams = WlanParams()) -> float:
    """T_S-R: the LocationEstimate's transfer, seconds."""
    return wlan.estimate_bits / wlan.rate_bps + wlan.collision_delay_s + wlan.propagation_s


def localization_time(
    tags: npt.ArrayLike,
    processing_flops: npt.ArrayLike,
    *,
    variant: AlohaVariant = "slotted",
    flops_per_s: float = 1e9,
    aloha: AlohaParams = AlohaParams(),
    wlan: WlanParams = WlanParams(),
) -> FloatArray:
    """MLT = T_TR + T_R-S + T_pr + T_S-R in seconds."""
    processing = np.asarray(processing_flops, dtype=float) / flops_per_s
    return (
        tag_reading_time(tags, variant, aloha)
        + taglist_transfer_time(tags, wlan)
        + processing
        + estimate_transfer_time(wlan)
    )
