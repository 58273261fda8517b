"""The student registry on a real SQLite file, and the `roomsense floor students` commands."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roomsense.agents.cli import main
from roomsense.agents.floor.errors import RegistryError
from roomsense.agents.floor.registry import StudentRegistry, registry_path, student_id_for
from roomsense.protocol.deployment import Deployment, parse_deployment
from roomsense.protocol.floor.config import FloorConfig

AMIRA_LEFT, AMIRA_RIGHT, OMAR = "0A00B1C2D3", "0A00B1C2E3", "0A00B1C2D4"


def test_add_lookup_list_remove(tmp_path: Path) -> None:
    path = tmp_path / "students.sqlite3"
    with StudentRegistry(path) as registry:
        registry.add("amira", "Amira", [AMIRA_LEFT.lower(), AMIRA_RIGHT], "3A")
        registry.add("omar", "Omar", [OMAR], "3B")
        assert registry.lookup(AMIRA_RIGHT).name == "Amira"  # type: ignore[union-attr]
        assert registry.lookup("not-a-tag") is None
        assert registry.tag_map() == {AMIRA_LEFT: "amira", AMIRA_RIGHT: "amira", OMAR: "omar"}
        removed = registry.remove(AMIRA_RIGHT)
        assert removed is not None and removed.tags == (AMIRA_RIGHT,)
        assert registry.get("amira").tags == (AMIRA_LEFT,)  # type: ignore[union-attr]
    with StudentRegistry(path) as reopened:  # durable, and the schema migration runs once
        assert [s.id for s in reopened.list()] == ["amira", "omar"]
        assert reopened.remove("omar") is not None
        assert reopened.lookup(OMAR) is None


def test_a_tag_belongs_to_one_child(tmp_path: Path) -> None:
    with StudentRegistry(tmp_path / "s.sqlite3") as registry:
        registry.add("amira", "Amira", [AMIRA_LEFT])
        with pytest.raises(RegistryError, match="already worn by student 'amira'"):
            registry.add("omar", "Omar", [AMIRA_LEFT])
        assert registry.get("omar") is None  # the failed add left nothing behind


@pytest.mark.parametrize(
    ("student_id", "name", "tags", "message"),
    [
        ("amira s", "Amira", [AMIRA_LEFT], "not a valid key chunk"),
        ("amira", " ", [AMIRA_LEFT], "name is empty"),
        ("amira", "Amira", ["12345"], "not 10 hex digits"),
    ],
)
def test_bad_entries_are_rejected_with_what_was_wrong(
    tmp_path: Path, student_id: str, name: str, tags: list[str], message: str
) -> None:
    with StudentRegistry(tmp_path / "s.sqlite3") as registry, pytest.raises(RegistryError, match=message):
        registry.add(student_id, name, tags)


def floor_text(students_db: str) -> str:
    return f'site = "s"\nroom = "r"\n[[floors]]\nid = "f"\ntiles = 1\ncolumns = 1\nstudents_db = "{students_db}"\n'


def floor_with_registry(students_db: str, root: str) -> tuple[Deployment, FloorConfig]:
    deployment = parse_deployment(floor_text(students_db), root=root)
    return deployment, deployment.floors[0]


def test_ids_and_the_registry_file_relative_to_the_deployment() -> None:
    assert student_id_for("Amira S.") == "amira-s"
    assert registry_path(*floor_with_registry("sqlite:///var/students.sqlite3", "rooms/a")) == Path(
        "rooms/a/var/students.sqlite3"
    )
    assert registry_path(*floor_with_registry("students.sqlite3", "/srv/a")) == Path("/srv/a/students.sqlite3")
    assert registry_path(*floor_with_registry("sqlite:////abs/s.sqlite3", "rooms/a")) == Path("/abs/s.sqlite3")
    with pytest.raises(RegistryError, match="floor 'f': students_db"):
        registry_path(*floor_with_registry("sqlite://relative", "rooms/a"))


def test_students_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "cli.sqlite3")
    assert main(["floor", "students", "add", "--name", "Salma K.", "--class", "3B", "--tag", OMAR, "--db", db]) == 0
    assert main(["floor", "students", "add", "--name", "Amira", "--tag", AMIRA_LEFT, "--db", db]) == 0
    capsys.readouterr()
    assert main(["floor", "students", "list", "--json", "--db", db]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed == [
        {"id": "amira", "name": "Amira", "class": "", "tags": [AMIRA_LEFT]},
        {"id": "salma-k", "name": "Salma K.", "class": "3B", "tags": [OMAR]},
    ]
    assert main(["floor", "students", "remove", "salma-k", "--db", db]) == 0
    assert main(["floor", "students", "remove", "salma-k", "--db", db]) == 2
    assert "no student or tag 'salma-k'" in capsys.readouterr().err
    assert main(["floor", "students", "add", "--name", "X", "--tag", "nothex", "--db", db]) == 2
    assert "not 10 hex digits" in capsys.readouterr().err


def test_students_commands_use_the_registry_in_the_deployments_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    room = tmp_path / "room"
    room.mkdir()
    (room / "deployment.toml").write_text(floor_text("sqlite:///var/students.sqlite3"))
    assert main(["floor", "students", "add", "--name", "Omar", "--tag", OMAR, "-d", str(room)]) == 0
    assert (room / "var" / "students.sqlite3").exists()
    capsys.readouterr()
    assert main(["floor", "students", "list", "--json", "-d", str(room)]) == 0
    assert [s["id"] for s in json.loads(capsys.readouterr().out)] == ["omar"]
