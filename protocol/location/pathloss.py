"""The log-distance path-loss model of the two-way reader-tag link (eq. 1-3 of the interference paper).

``PL(d) = PL0 + 10 N log10(d / d0) + X_sigma`` and ``RSS(d) = Pt - PL(d)``. Distances are metres.
Below ``min_distance`` (the near field) the model is held constant, so RSS stays monotonic and
negative and the weights ``1 / |RSS|`` of the weighted average stay finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PathLossModel:
    """A 915 MHz backscatter link budget; the defaults give RSS(1 m) = -40 dBm, RSS(5 m) = -65 dBm."""

    tx_power_dbm: float = 30.0
    pl0_db: float = 70.0
    d0: float = 1.0
    exponent: float = 3.6
    min_distance: float = 0.1

    def path_loss(self, distance: npt.ArrayLike, fading_db: npt.ArrayLike = 0.0) -> FloatArray:
        """PL(d) in dB (eq. 1), with an optional fading term ``X_sigma`` in dB."""
        d = np.maximum(np.asarray(distance, dtype=float), self.min_distance)
        return self.pl0_db + 10.0 * self.exponent * np.log10(d / self.d0) + np.asarray(fading_db, dtype=float)

    def rss(self, distance: npt.ArrayLike, fading_db: npt.ArrayLike = 0.0) -> FloatArray:
        """RSS(d) = Pt - PL(d) in dBm (eq. 2)."""
        return self.tx_power_dbm - self.path_loss(distance, fading_db)

    def distance(self, rss_dbm: npt.ArrayLike) -> FloatArray:
        """The distance that the model without fading maps to ``rss_dbm`` (its inverse), in metres."""
        loss = self.tx_power_dbm - np.asarray(rss_dbm, dtype=float)
        d = self.d0 * 10.0 ** ((loss - self.pl0_db) / (10.0 * self.exponent))
        return np.maximum(d, self.min_distance)

    def threshold_for_range(self, read_range: float) -> float:
        """The decoding threshold TH (dBm) whose maximum read range (eq. 3) is ``read_range``."""
        return float(self.rss(read_range))

    def range_factor(self, fading_db: npt.ArrayLike) -> FloatArray:
        """``10^(X / 10N)``: how much fading of ``X`` dB stretches the apparent distance."""
        return 10.0 ** (np.asarray(fading_db, dtype=float) / (10.0 * self.exponent))
