"""Reading a deployment from disk: its ``deployment.toml`` and the files it names.

:mod:`roomsense.protocol.deployment` decodes and validates text; this module
does the I/O around it, so the protocol package never opens a file.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from roomsense.protocol.deployment import DEPLOYMENT_FILE, Deployment, inline_tag_map, parse_deployment, parse_tag_map
from roomsense.protocol.errors import ConfigError
from roomsense.protocol.messages import CarpetCell


def deployment_file(path: str | Path) -> Path:
    """The ``deployment.toml`` a path names: the file itself, or the one inside a folder."""
    path = Path(path)
    return path / DEPLOYMENT_FILE if path.is_dir() else path


def load_deployment(path: str | Path) -> Deployment:
    """Load and validate a deployment folder (or its ``deployment.toml``)."""
    file = deployment_file(path)
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read deployment: {exc.strerror}", source=str(file)) from None
    return parse_deployment(raw, source=str(file), root=str(file.parent))


def read_tag_map(deployment: Deployment) -> dict[str, CarpetCell]:
    """UID → carpet cell, from the deployment's ``[[tags]]`` and its ``tag_map_file`` (CSV: uid,carpet,m,n,x,y)."""
    mapping = inline_tag_map(deployment)
    if deployment.tag_map_file:
        mapping.update(_tag_map_file(str(deployment.resolve(deployment.tag_map_file))))
    return mapping


@lru_cache(maxsize=16)
def _tag_map_file(path: str) -> dict[str, CarpetCell]:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read tag map: {exc.strerror}", source=path) from None
    return parse_tag_map(text, source=path)
