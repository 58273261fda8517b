"""Reading a deployment from disk: its ``deployment.toml`` and the files it names.

:mod:`roomsense.protocol.deployment` decodes and validates text; this module
does the I/O around it, so the protocol package never opens a file.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from roomsense.protocol.building import BUILDING_ROOM, Building, is_building, parse_building, single_room_building
from roomsense.protocol.deployment import DEPLOYMENT_FILE, Deployment, inline_tag_map, parse_deployment, parse_tag_map
from roomsense.protocol.errors import ConfigError
from roomsense.protocol.messages import CarpetCell

from .errors import UsageError

ENVIRONMENT = "ROOMSENSE_DEPLOYMENT"
DEMO = Path("deployments") / "smart-room"
HOW_TO_GIVE = (
    f"give one with -d FOLDER (a folder holding {DEPLOYMENT_FILE}, or the file), set {ENVIRONMENT}=FOLDER, "
    f"or run the command inside a deployment's folder"
)


class DeploymentNotFound(UsageError):
    """No deployment where one was looked for; the message says where it looked and how to give one."""


def deployment_file(path: str | Path) -> Path:
    """The ``deployment.toml`` a path names: the file itself, or the one inside a folder."""
    path = Path(path)
    return path / DEPLOYMENT_FILE if path.is_dir() else path


def locate_deployment(given: str | Path | None = None, *, cwd: Path | None = None) -> Path:
    """The ``deployment.toml`` to use: ``given`` (a ``-d``), else ``$ROOMSENSE_DEPLOYMENT``, else the nearest
    ``deployment.toml`` in the current folder or above it, else the demo's (``deployments/smart-room``) when the
    current folder holds it. Raises :class:`DeploymentNotFound` naming where it looked.
    """
    here = Path.cwd() if cwd is None else cwd
    if given is not None and str(given) != "":
        file = deployment_file(given if Path(given).is_absolute() else here / given)
        if not file.is_file():
            raise DeploymentNotFound(f"{given}: no {DEPLOYMENT_FILE} there; {HOW_TO_GIVE}")
        return file
    from_environment = os.environ.get(ENVIRONMENT, "")
    if from_environment:
        file = deployment_file(from_environment)
        if not file.is_file():
            raise DeploymentNotFound(f"{ENVIRONMENT}={from_environment}: no {DEPLOYMENT_FILE} there; {HOW_TO_GIVE}")
        return file
    for folder in (here, *here.parents):
        if (folder / DEPLOYMENT_FILE).is_file():
            return folder / DEPLOYMENT_FILE
    if (here / DEMO / DEPLOYMENT_FILE).is_file():
        return here / DEMO / DEPLOYMENT_FILE
    raise DeploymentNotFound(f"no deployment given and no {DEPLOYMENT_FILE} in {here} or above; {HOW_TO_GIVE}")


def load_deployment(
    path: str | Path | None = None, *, room: str | None = None, object_id: str | None = None
) -> Deployment:
    """Load and validate a deployment folder (or its ``deployment.toml``); ``None`` looks for one (see
    :func:`locate_deployment`).

    A building's file gives the view of one of its rooms: ``room``, else the room that lists ``object_id``,
    else its only room; ``room="building"`` gives the building-wide view (:meth:`Building.site_view`).
    """
    file, raw = _read(path)
    if not is_building(raw):
        deployment = parse_deployment(raw, source=_shown(file), root=str(file.parent))
        if room not in (None, "", deployment.room):
            raise UsageError(f"{_shown(file)} is the deployment of room {deployment.room!r}, not of {room!r}")
        return deployment
    building = parse_building(raw, source=_shown(file), root=str(file.parent))
    if not room and object_id:
        room = building.room_of_object(object_id)
    if not room:
        if len(building.rooms) != 1:
            raise UsageError(
                f"{_shown(file)} is a building of {len(building.rooms)} rooms ({', '.join(building.room_ids)}): "
                "say which with --room ROOM"
            )
        room = building.rooms[0].id
    return building.site_view() if room == BUILDING_ROOM else building.room(room)


def load_building(path: str | Path | None = None) -> Building:
    """Load and validate a building's deployment; a single room's is read as a building of that one room."""
    file, raw = _read(path)
    if is_building(raw):
        return parse_building(raw, source=_shown(file), root=str(file.parent))
    return single_room_building(parse_deployment(raw, source=_shown(file), root=str(file.parent)))


def _read(path: str | Path | None) -> tuple[Path, bytes]:
    file = locate_deployment(path)
    try:
        return file, file.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read deployment: {exc.strerror}", source=str(file)) from None


def _shown(file: Path) -> str:
    """The file as a person gave it: relative to the current folder when it lies below it."""
    try:
        return str(file.relative_to(Path.cwd()))
    except ValueError:
        return str(file)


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
