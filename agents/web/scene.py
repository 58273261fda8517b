"""The deployment drawn to scale: what the page needs to draw each room before any sample arrives.

A scene is JSON: one entry per room (a single-room deployment is a building of one room), each with its
carpets (pads and tag cells in the carpet's own frame, and the frame's origin and rotation in the room),
its zones, floors (tiles), tag grids, objects (size and kind) and terminals, and the room's bounds.
Every length is in cm, room coordinates (y up, as in the deployment).
"""

from __future__ import annotations

from typing import Any

from roomsense.protocol.building import Building
from roomsense.protocol.deployment import Carpet
from roomsense.protocol.floor.config import FloorConfig
from roomsense.protocol.geometry import CarpetFrame, tag_table

Bounds = tuple[float, float, float, float]


def scene(building: Building, *, single: bool) -> dict[str, Any]:
    """The scene of every room of ``building`` (``single``: it is a single-room deployment)."""
    return {
        "site": building.site,
        "building": not single,
        "description": building.description,
        "rooms": [room_scene(building, room.id) for room in building.rooms],
    }


def room_scene(building: Building, room_id: str) -> dict[str, Any]:
    room = building.room_config(room_id)
    carpets = [carpet_scene(carpet) for carpet in room.carpets]
    zones = [{"id": z.id, "kind": z.kind, "polygon": [list(p) for p in z.polygon]} for z in room.zones]
    floors = [floor_scene(floor) for floor in room.floors]
    grids = [
        {
            "id": g.id,
            "origin": list(g.origin),
            "length": g.length,
            "width": g.width,
            "spacing": g.spacing,
        }
        for g in room.tag_grids
    ]
    objects = [{"id": o.id, "kind": o.kind, "a": o.a, "b": o.b} for o in room.objects]
    terminals = [{"id": t.id, "grid": t.grid, "algorithm": t.algorithm, "mode": t.mode} for t in room.terminals]
    return {
        "id": room.id,
        "prefix": f"{building.site}/{room.id}",
        "description": room.description,
        "carpets": carpets,
        "zones": zones,
        "floors": floors,
        "grids": grids,
        "objects": objects,
        "terminals": terminals,
        "bounds": list(_bounds(carpets, zones, floors, grids)),
    }


def carpet_scene(carpet: Carpet) -> dict[str, Any]:
    """A carpet in its own frame: its pads, its tagged cells (centres), and where the frame lies in the room."""
    frame = CarpetFrame.of(carpet)
    width, height = carpet.pads_m * carpet.pad_width, carpet.pads_n * carpet.pad_height
    pads = [
        [(m - 1) * carpet.pad_width, (n - 1) * carpet.pad_height, carpet.pad_width, carpet.pad_height]
        for m in range(1, carpet.pads_m + 1)
        for n in range(1, carpet.pads_n + 1)
    ]
    tags = [[round(float(x), 2), round(float(y), 2)] for x, y in tag_table(carpet).carpet_xy]
    corners = [frame.to_room(x, y) for x, y in ((0.0, 0.0), (width, 0.0), (width, height), (0.0, height))]
    return {
        "id": carpet.id,
        "origin": list(carpet.origin),
        "rotation": frame.rotation_deg,
        "width": width,
        "height": height,
        "pads": pads,
        "tag_size": [carpet.tag_width, carpet.tag_height],
        "tags": tags,
        "corners": [list(c) for c in corners],
    }


def floor_scene(floor: FloorConfig) -> dict[str, Any]:
    """A floor's tiles, numbered 1..N row by row from its origin."""
    tiles = []
    for index in range(floor.tiles):
        row, column = divmod(index, floor.columns)
        x = floor.origin[0] + column * floor.tile_width
        y = floor.origin[1] + row * floor.tile_height
        tiles.append({"tile": index + 1, "x": x, "y": y})
    return {
        "id": floor.id,
        "tiles": tiles,
        "columns": floor.columns,
        "tile_width": floor.tile_width,
        "tile_height": floor.tile_height,
        "origin": list(floor.origin),
    }


def _bounds(carpets: list[dict], zones: list[dict], floors: list[dict], grids: list[dict]) -> Bounds:
    """The smallest rectangle holding everything drawn (a 300 x 200 cm room when the deployment draws nothing)."""
    xs: list[float] = []
    ys: list[float] = []
    for carpet in carpets:
        xs += [c[0] for c in carpet["corners"]]
        ys += [c[1] for c in carpet["corners"]]
    for zone in zones:
        xs += [p[0] for p in zone["polygon"]]
        ys += [p[1] for p in zone["polygon"]]
    for floor in floors:
        for tile in floor["tiles"]:
            xs += [tile["x"], tile["x"] + floor["tile_width"]]
            ys += [tile["y"], tile["y"] + floor["tile_height"]]
    for grid in grids:
        xs += [grid["origin"][0], grid["origin"][0] + grid["length"]]
        ys += [grid["origin"][1], grid["origin"][1] + grid["width"]]
    if not xs:
        return (0.0, 0.0, 300.0, 200.0)
    return (min(xs), min(ys), max(xs), max(ys))
