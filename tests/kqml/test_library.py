"""roomsense.kqml is a KQML library on its own: it imports the standard library and itself, nothing else."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

KQML = Path(__file__).resolve().parents[2] / "kqml"


def absolute_imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(KQML.rglob("*.py")), ids=lambda path: path.name)
def test_module_imports_only_the_standard_library_and_its_own_package(path: Path) -> None:
    outside = {
        name
        for name in absolute_imports(path)
        if name.split(".")[0] not in sys.stdlib_module_names | {"__future__"} and not name.startswith("roomsense.kqml")
    }
    assert outside == set()


def test_the_package_has_its_modules() -> None:
    assert {"syntax.py", "server.py", "bridge.py", "client.py"} <= {path.name for path in KQML.glob("*.py")}
