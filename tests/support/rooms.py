"""Deployment texts of the test rooms: the lab's one carpet, the four-reader cart and the zoned context room."""

from __future__ import annotations

from pathlib import Path

CARPET = """
[[carpets]]
id = "main"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 5
pads_n = 3
columns = 7
rows = 11
layout = { pattern = "checkerboard", parity = 0 }
"""

ZONES = """
[[zones]]
id = "stage"
polygon = [[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0]]

[[zones]]
id = "audience"
polygon = [[400.0, 0.0], [600.0, 0.0], [600.0, 200.0], [400.0, 200.0]]
"""


def cart(object_id: str = "cart", motion: str | None = None) -> str:
    """An ``[[objects]]`` entry: a 49 x 55 cm object with a reader near each corner, moving as ``motion`` says."""
    entry = f"""
[[objects]]
id = "{object_id}"
a = 49.0
b = 55.0
readers = [
  {{ id = "R1", offset = [20.5, -23.5] }},
  {{ id = "R2", offset = [-20.5, -23.5] }},
  {{ id = "R3", offset = [-20.5, 23.5] }},
  {{ id = "R4", offset = [20.5, 23.5] }},
]
"""
    return entry if motion is None else entry + f"motion = {motion}\n"


def carpet_room(**agent: float | int) -> str:
    """The room ``lab/test`` with the one carpet and these ``[agent]`` settings."""
    settings = "".join(f"{name} = {value!r}\n" for name, value in agent.items())
    return f'\nsite = "lab"\nroom = "test"\n[agent]\n{settings}' + CARPET


def cart_room(motion: str, **agent: float | int) -> str:
    """:func:`carpet_room` with the cart on it, moving as ``motion`` says."""
    return carpet_room(**agent) + cart(motion=motion)


def zoned_room(room: str, tables: str = "") -> str:
    """A room of site ``lab`` with a stage and an audience zone and no carpet, on the router ``{endpoint}``.

    ``tables`` adds TOML tables; the text is a ``str.format`` template with the one field ``endpoint``.
    """
    return f"""
site = "lab"
room = "{room}"

[zenoh]
mode = "client"
connect = ["{{endpoint}}"]

[kqml]
enabled = false

[context]
proximity_cm = 100.0
proximity_hysteresis_cm = 10.0
facing_deg = 20.0
facing_range_cm = 500.0

[agent]
ring_size = 4096

[validation]
ad_hoc_objects = true
{tables}{ZONES}"""


def write_deployment(folder: Path, text: str) -> Path:
    """``text`` as ``folder/deployment.toml``; the folder, made if need be."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "deployment.toml").write_text(text)
    return folder
