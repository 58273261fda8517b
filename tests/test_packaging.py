"""The distribution installs under the roomsense namespace and never as a top-level kqml/agents/protocol."""

import importlib.util
from pathlib import Path

import roomsense.agents
import roomsense.kqml
import roomsense.protocol

ROOT = Path(__file__).resolve().parents[1]


def test_packages_map_onto_the_three_folders() -> None:
    assert Path(roomsense.agents.__file__).parent == ROOT / "agents"
    assert Path(roomsense.kqml.__file__).parent == ROOT / "kqml"
    assert Path(roomsense.protocol.__file__).parent == ROOT / "protocol"


def test_top_level_names_are_not_ours() -> None:
    for name in ("agents", "protocol", "kqml"):
        spec = importlib.util.find_spec(name)
        # pykqml is installed by the test extra: then ``kqml`` must be pykqml, never our folder.
        if spec is not None and spec.origin:
            origin = Path(spec.origin).resolve()
            for folder in ("agents", "protocol", "kqml"):
                assert not origin.is_relative_to(ROOT / folder), f"{name} resolves to {origin}"
