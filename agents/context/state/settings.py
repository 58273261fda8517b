"""The rules' thresholds, from a deployment's ``[context]``."""

from __future__ import annotations

from dataclasses import dataclass

from roomsense.agents.context.errors import ContextError
from roomsense.protocol.deployment import ContextConfig


@dataclass(frozen=True)
class StateSettings:
    proximity_cm: float = 150.0
    proximity_hysteresis_cm: float = 10.0
    facing_deg: float = 30.0
    facing_hysteresis_deg: float = 5.0
    facing_range_cm: float = 800.0
    zone_sigma_k: float = 2.0

    def __post_init__(self) -> None:
        for name in ("proximity_cm", "facing_range_cm"):
            if not getattr(self, name) > 0:
                raise ContextError(f"[context] {name} must be > 0, got {getattr(self, name)}")
        for name in ("proximity_hysteresis_cm", "facing_hysteresis_deg", "zone_sigma_k"):
            if not getattr(self, name) >= 0:
                raise ContextError(f"[context] {name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.facing_deg <= 180:
            raise ContextError(f"[context] facing_deg must be in (0, 180], got {self.facing_deg}")

    @classmethod
    def from_config(cls, config: ContextConfig) -> StateSettings:
        return cls(
            proximity_cm=config.proximity_cm,
            proximity_hysteresis_cm=config.proximity_hysteresis_cm,
            facing_deg=config.facing_deg,
            facing_hysteresis_deg=config.facing_hysteresis_deg,
            facing_range_cm=config.facing_range_cm,
            zone_sigma_k=config.zone_sigma_k,
        )
