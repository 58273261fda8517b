"""Deployments as text: decoding with field paths, the tag-map CSV, and paths resolved against the folder."""

from __future__ import annotations

import pytest

from roomsense.protocol.deployment import Deployment, inline_tag_map, parse_deployment, parse_tag_map
from roomsense.protocol.errors import ConfigError
from roomsense.protocol.messages import CarpetCell

from .conftest import SMART_ROOM

ROOM = 'site = "lab"\nroom = "test"\n'


def deployment(extra: str = "", *, root: str = "/srv/rooms/lab") -> Deployment:
    return parse_deployment(ROOM + extra, source="lab/deployment.toml", root=root)


# ---------------------------------------------------------------- decoding


def test_the_smart_room_decodes_with_its_folder_as_root() -> None:
    assert SMART_ROOM.keys.prefix == "lab/smart-room"
    assert SMART_ROOM.root.endswith("deployments/smart-room")
    assert [reader.id for reader in SMART_ROOM.object("stand").readers] == ["R1", "R2", "R3", "R4"]


@pytest.mark.parametrize(
    "extra, path, words",
    [
        ("[kqml]\nport = 'six'\n", "$.kqml.port", "Expected `int`, got `str`"),
        ("[kqml]\nprot = 6200\n", "$.kqml", "unknown field `prot`"),
        ("[[zones]]\nid = 'z'\npolygon = [[0.0, 0.0], [1.0, 1.0]]\n", "$.zones[0].polygon", "at least 3 corners"),
    ],
)
def test_a_bad_field_is_named_with_its_file_and_path(extra: str, path: str, words: str) -> None:
    with pytest.raises(ConfigError, match=words) as caught:
        deployment(extra)
    assert caught.value.source == "lab/deployment.toml" and caught.value.path == path
    assert str(caught.value).startswith(f"lab/deployment.toml: {path}: ")


def test_site_and_room_must_be_key_chunks() -> None:
    with pytest.raises(ConfigError, match=r"room 'two words' is not a valid key chunk") as caught:
        parse_deployment('site = "lab"\nroom = "two words"\n', source="x.toml")
    assert caught.value.path == "$.room"


def test_text_that_is_not_toml_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_deployment("site = ", source="x.toml")


# ---------------------------------------------------------------- tag maps

TAG_MAP = """# uid,carpet,m,n,x,y
uid,carpet,m,n,x,y
0a1b2c3d4e, main ,1,2,3,4

 1122334455,,5,1,7,11
"""


def test_tag_map_rows_become_carpet_cells() -> None:
    assert parse_tag_map(TAG_MAP) == {
        "0A1B2C3D4E": CarpetCell(1, 2, 3, 4, carpet="main"),
        "1122334455": CarpetCell(5, 1, 7, 11, carpet=""),
    }


@pytest.mark.parametrize(
    "row, words",
    [
        ("0A1B2C3D4E,main,1,2,3\n", "expected uid,carpet,m,n,x,y"),
        ("0A1B2C3D4E,main,1,2,3,four\n", "invalid literal for int"),
        ("0A1B2C3D4E,main,1,2,3,4,5\n", "too many values"),
    ],
)
def test_a_bad_tag_map_row_names_its_line_and_source(row: str, words: str) -> None:
    with pytest.raises(ConfigError, match=words) as caught:
        parse_tag_map("uid,carpet,m,n,x,y\n" + row, source="tags.csv")
    assert str(caught.value).startswith("tags.csv: line 2: ")


def test_inline_tags_are_a_tag_map_too() -> None:
    tags = deployment(
        '[[tags]]\nuid = "0a1b2c3d4e"\ncell = [1, 2, 3, 4]\n\n[[tags]]\nuid = "FF"\ncell = [2, 1, 1, 1]\n'
    )
    assert inline_tag_map(tags) == {"0A1B2C3D4E": CarpetCell(1, 2, 3, 4), "FF": CarpetCell(2, 1, 1, 1)}


# ---------------------------------------------------------------- paths relative to the deployment's folder


@pytest.mark.parametrize(
    "named, resolved",
    [
        ("pki/ca.pem", "/srv/rooms/lab/pki/ca.pem"),
        ("../shared/secret", "/srv/rooms/lab/../shared/secret"),
        ("/etc/roomsense/ca.pem", "/etc/roomsense/ca.pem"),
    ],
)
def test_resolve_joins_relative_paths_to_the_folder(named: str, resolved: str) -> None:
    assert deployment().resolve(named).as_posix() == resolved


def test_without_a_folder_paths_stay_as_named() -> None:
    assert deployment(root="").resolve("pki/ca.pem").as_posix() == "pki/ca.pem"
    assert deployment(root="").resolve_url("sqlite:///var/h.sqlite3") == "sqlite:///var/h.sqlite3"


@pytest.mark.parametrize(
    "url, resolved",
    [
        ("sqlite:///var/history.sqlite3", "sqlite:////srv/rooms/lab/var/history.sqlite3"),
        ("sqlite:////data/history.sqlite3", "sqlite:////data/history.sqlite3"),
        ("sqlite:///:memory:", "sqlite:///:memory:"),
        ("sqlite:///", "sqlite:///"),
        ("postgresql://room@db.lab:5432/history", "postgresql://room@db.lab:5432/history"),
        ("var/history.sqlite3", "/srv/rooms/lab/var/history.sqlite3"),
        ("/data/history.sqlite3", "/data/history.sqlite3"),
        ("", ""),
    ],
)
def test_resolve_url_resolves_only_relative_file_paths(url: str, resolved: str) -> None:
    assert deployment().resolve_url(url) == resolved


@pytest.mark.parametrize(
    ("text", "where", "hint"),
    [
        ("[kqm]\nport = 1\n", "d.toml: $: Object contains unknown field `kqm`", "did you mean `kqml`?"),
        ("sitee = 1\n", "d.toml: $: Object contains unknown field `sitee`", "did you mean `site`?"),
        ("[kqml]\nprt = 1\n", "d.toml: $.kqml: Object contains unknown field `prt`", "did you mean `port`?"),
        (
            '[[objects]]\nid = "x"\na = 1\nb = 2\nreaders = [{ id = "R1", offset = [0, 0], spek = "sim://" }]\n',
            "d.toml: $.objects[0].readers[0]: Object contains unknown field `spek`",
            "(known here: id, offset, spec); did you mean `spec`?",
        ),
    ],
)
def test_an_unknown_key_is_named_whole_with_its_place_and_the_known_ones(text: str, where: str, hint: str) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_deployment('site = "lab"\nroom = "r"\n' + text, source="d.toml")
    message = str(caught.value)
    assert message.startswith(where) and message.endswith(hint), message
    assert "root" not in message.partition("known here:")[2]


def test_a_missing_top_level_key_is_named_whole() -> None:
    with pytest.raises(ConfigError, match=r"^d.toml: \$: Object missing required field `site`$"):
        parse_deployment('room = "r"\n', source="d.toml")
