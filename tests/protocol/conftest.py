"""What the protocol tests share: the smart-room deployment, decoded by the protocol package alone."""

from __future__ import annotations

from pathlib import Path

from roomsense.protocol.deployment import DEPLOYMENT_FILE, Deployment, parse_deployment

ROOT = Path(__file__).resolve().parents[2]
"""The repository's root folder."""


def smart_room() -> Deployment:
    """``deployments/smart-room``: the carpet paper's room, its 3 x 5 carpet and its four-reader stand."""
    folder = ROOT / "deployments" / "smart-room"
    file = folder / DEPLOYMENT_FILE
    return parse_deployment(file.read_bytes(), source=str(file), root=str(folder))


SMART_ROOM = smart_room()
CARPET = SMART_ROOM.carpet()
STAND = SMART_ROOM.object("stand")
