"""The base of every deployment config struct."""

import msgspec

Point = tuple[float, float]


class ConfigStruct(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Frozen, keyword-only, unknown keys rejected (so a typo is an error with its path)."""
