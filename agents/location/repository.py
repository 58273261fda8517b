"""Builds a deployment's tag-position repository and estimator, reading grids' CSV files."""

from __future__ import annotations

from roomsense.protocol.deployment import Deployment
from roomsense.protocol.location.config import TagGridConfig, TerminalConfig
from roomsense.protocol.location.estimator import LocationEstimator
from roomsense.protocol.location.repository import TagRepository
from roomsense.protocol.location.validate import validate_location

from .errors import LocationAgentError


def _csv_text(deployment: Deployment, grid: TagGridConfig) -> str | None:
    if not grid.file:
        return None
    path = deployment.resolve(grid.file)
    try:
        return path.read_text()
    except OSError as exc:
        raise LocationAgentError(f"tag grid {grid.id!r}: cannot read {path}: {exc.strerror}") from None


def load_repository(deployment: Deployment) -> TagRepository:
    """Every tag of every grid of the deployment; a deployment without grids is an error."""
    if not deployment.tag_grids:
        raise LocationAgentError(f"deployment {deployment.root or deployment.room!r} has no [[tag_grids]]")
    validate_location(deployment.tag_grids, deployment.terminals, source=deployment.root)
    return TagRepository.from_grids((grid, _csv_text(deployment, grid)) for grid in deployment.tag_grids)


def load_estimator(deployment: Deployment) -> LocationEstimator:
    return LocationEstimator.for_grids(load_repository(deployment), deployment.tag_grids)


def find_terminal(deployment: Deployment, terminal_id: str) -> TerminalConfig:
    for terminal in deployment.terminals:
        if terminal.id == terminal_id:
            return terminal
    known = ", ".join(t.id for t in deployment.terminals) or "none"
    raise LocationAgentError(f"no terminal {terminal_id!r} in the deployment (known: {known})")


def grid_of_terminal(deployment: Deployment, terminal: TerminalConfig) -> TagGridConfig:
    """The terminal's grid (its ``grid``, or the deployment's first)."""
    if not deployment.tag_grids:
        raise LocationAgentError("the deployment has no [[tag_grids]]")
    if not terminal.grid:
        return deployment.tag_grids[0]
    for grid in deployment.tag_grids:
        if grid.id == terminal.grid:
            return grid
    known = ", ".join(g.id for g in deployment.tag_grids)
    raise LocationAgentError(f"terminal {terminal.id!r}: no tag grid {terminal.grid!r} (known: {known})")
