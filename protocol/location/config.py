"""Deployment config of tag grids (the interference paper's square grid of UHF tags) and terminals."""

from __future__ import annotations

from typing import Literal

from ..configbase import ConfigStruct, Point


class TagGridConfig(ConfigStruct):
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


class TerminalConfig(ConfigStruct):
    """A reader-carrying terminal; ``mode`` is the paper's server-based or user-based positioning."""

    id: str
    grid: str = ""
    algorithm: Literal["sa", "wa", "ml", "nls"] = "wa"
    mode: Literal["server", "user"] = "server"
    spec: str = "sim://"
