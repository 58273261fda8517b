"""Deployment config of tag grids (the interference paper's square grid of UHF tags) and terminals."""

from __future__ import annotations

from typing import Literal

from roomsense.protocol.configbase import ConfigStruct, Point


class PathLossConfig(ConfigStruct, frozen=True):
    """The grid's two-way path-loss model (eq. 1-2), used to turn RSS into ranges; distances in metres."""

    tx_power_dbm: float = 30.0
    pl0_db: float = 70.0
    d0_m: float = 1.0
    exponent: float = 3.6
    min_distance_m: float = 0.1


class TagGridConfig(ConfigStruct, frozen=True):
    """A square grid of tags ``spacing`` cm apart covering ``length`` x ``width`` cm from ``origin``.

    Tag ids are ``<prefix><row>-<column>`` (1-based) unless a CSV ``file`` lists them.
    """

    id: str
    length: float
    width: float
    spacing: float
    origin: Point = (0.0, 0.0)
    prefix: str = ""
    file: str = ""
    path_loss: PathLossConfig = PathLossConfig()


class TerminalSimConfig(ConfigStruct, frozen=True):
    """How a simulated terminal walks its grid and reads it (the simulator's single-user physics).

    ``fading_var_db`` is the paper's fading degree sigma^2; ``miss`` the bound alpha of the
    per-tag non-detection probability U(0, alpha).
    """

    read_range_cm: float = 300.0
    speed_cm_s: float = 50.0
    scan_hz: float = 2.0
    fading_var_db: float = 3.3
    doi: float = 0.3
    miss: float = 0.1
    seed: int = 0


class TerminalConfig(ConfigStruct, frozen=True):
    """A reader-carrying terminal; ``mode`` is the paper's server-based or user-based positioning."""

    id: str
    grid: str = ""
    algorithm: Literal["sa", "wa", "ml", "nls"] = "wa"
    mode: Literal["server", "user"] = "server"
    spec: str = "sim://"
    sim: TerminalSimConfig = TerminalSimConfig()
