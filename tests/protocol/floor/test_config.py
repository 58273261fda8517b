"""Floor config validation: every bad field is named by its path."""

from __future__ import annotations

import pytest

from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.errors import ConfigError

BAD = """
site = "s"
room = "r"
[[floors]]
id = "f"
tiles = 4
columns = 2
{extra}
[[floors.masters]]
id = "m1"
spec = "sim://"
tiles = {tiles}
"""


@pytest.mark.parametrize(
    ("extra", "tiles", "path", "message"),
    [
        ("", "[1, 2, 5]", "$.floors[0].masters[0].tiles", "tile 5 is outside"),
        ("", "[1, 1]", "$.floors[0].masters[0].tiles", "already polled"),
        ("w = 12", "[1]", "$.floors[0].w", "must be >= 13"),
        ("leave_after_cycles = 0", "[1]", "$.floors[0].leave_after_cycles", "must be >= 1"),
        ('unknown_tags = "keep"', "[1]", "$.floors[0].unknown_tags", "'track' or 'ignore'"),
        ("sim = { error_rate = 1.5 }", "[1]", "$.floors[0].sim.error_rate", "probability"),
        ("bogus = 1", "[1]", "$.floors[0]", "bogus"),
    ],
)
def test_bad_floor_config_names_the_field(extra: str, tiles: str, path: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        parse_deployment(BAD.format(extra=extra, tiles=tiles), source="x.toml")
    assert info.value.path == path


def test_bad_student_tag_names_the_student() -> None:
    text = BAD.format(extra="", tiles="[1]") + '[[floors.students]]\nid = "a"\nname = "A"\ntags = ["xyz"]\n'
    with pytest.raises(ConfigError, match="not 10 hex digits") as info:
        parse_deployment(text)
    assert info.value.path == "$.floors[0].students[0].tags"
