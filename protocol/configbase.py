"""The base of every deployment config struct."""

import msgspec

Point = tuple[float, float]


class ConfigStruct(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Frozen, unknown keys rejected (so a typo is an error with its path).

    Subclasses inherit both settings; they repeat ``frozen=True`` in their class line so that type
    checkers, which do not see msgspec's inheritance of it, know them frozen too.
    """
