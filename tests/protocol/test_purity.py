"""roomsense.protocol is pure: no module of it opens a file or a socket, starts a process or a thread.

The scan reads every module's syntax tree, so a new module is covered the day it is added.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from .conftest import ROOT

PROTOCOL = ROOT / "protocol"

BANNED_MODULES = frozenset(
    {
        "asyncio",
        "concurrent",
        "ftplib",
        "glob",
        "http",
        "multiprocessing",
        "os",
        "requests",
        "select",
        "selectors",
        "serial",
        "shutil",
        "smtplib",
        "socket",
        "socketserver",
        "sqlite3",
        "ssl",
        "subprocess",
        "tempfile",
        "threading",
        "urllib",
        "zenoh",
    }
)
"""Modules whose only use is I/O, processes or threads."""

BANNED_CALLS = frozenset({"open", "input", "exec", "eval", "__import__"})
"""Builtins that read or write outside the process, or load code."""

BANNED_METHODS = frozenset(
    {
        # pathlib.Path touching the file system
        "read_text",
        "read_bytes",
        "write_text",
        "write_bytes",
        "exists",
        "is_file",
        "is_dir",
        "iterdir",
        "glob",
        "rglob",
        "stat",
        "lstat",
        "mkdir",
        "rmdir",
        "unlink",
        "touch",
        "samefile",
        # numpy and tomllib file readers and writers
        "load",
        "loadtxt",
        "genfromtxt",
        "fromfile",
        "tofile",
        "save",
        "savetxt",
        "savez",
    }
)
"""Method names that only file-system and file-reading APIs have."""

NO_ARGUMENT_METHODS = frozenset({"resolve", "absolute", "cwd", "home"})
"""``Path`` methods that look at the file system or the working directory when called bare
(``Deployment.resolve(relative)`` takes a path and is pure: it only joins)."""


def violations(source: str) -> list[str]:
    """Every I/O, process or thread use in ``source``, as ``line: what``."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [f"{node.lineno}: import {a.name}" for a in node.names if a.name.split(".")[0] in BANNED_MODULES]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.split(".")[0] in BANNED_MODULES:
                found.append(f"{node.lineno}: from {node.module} import …")
            if node.module == "io":
                found += [f"{node.lineno}: from io import {a.name}" for a in node.names if a.name != "StringIO"]
        elif isinstance(node, ast.Call):
            func = node.func
            if isinstance(func, ast.Name) and func.id in BANNED_CALLS:
                found.append(f"{node.lineno}: {func.id}()")
            elif isinstance(func, ast.Attribute):
                bare = not node.args and not node.keywords
                if func.attr in BANNED_METHODS or (bare and func.attr in NO_ARGUMENT_METHODS):
                    found.append(f"{node.lineno}: .{func.attr}()")
                elif isinstance(func.value, ast.Name) and func.value.id == "io" and func.attr != "StringIO":
                    found.append(f"{node.lineno}: io.{func.attr}()")
    return found


def modules() -> list[Path]:
    return sorted(PROTOCOL.rglob("*.py"))


def imported(source: str) -> set[str]:
    """The absolute modules ``source`` imports (relative imports stay inside the package)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_the_scan_covers_every_module_of_the_package() -> None:
    names = {path.relative_to(PROTOCOL).as_posix() for path in modules()}
    assert {"deployment.py", "codec.py", "messages.py", "estimators/api.py", "floor/config.py"} <= names
    assert len(names) >= 30


@pytest.mark.parametrize("path", modules(), ids=lambda path: path.relative_to(PROTOCOL).as_posix())
def test_module_does_no_io(path: Path) -> None:
    assert violations(path.read_text()) == []


@pytest.mark.parametrize("path", modules(), ids=lambda path: path.relative_to(PROTOCOL).as_posix())
def test_module_imports_only_the_standard_library_msgspec_numpy_and_the_protocol(path: Path) -> None:
    outside = {
        name
        for name in imported(path.read_text())
        if name.split(".")[0] not in sys.stdlib_module_names | {"msgspec", "numpy", "__future__"}
        and not (name + ".").startswith("roomsense.protocol.")
    }
    assert outside == set()


@pytest.mark.parametrize(
    "source",
    [
        "open('tags.csv')",
        "import socket",
        "import os.path",
        "from urllib.request import urlopen",
        "from subprocess import run",
        "import sqlite3",
        "import threading",
        "Path(p).read_text()",
        "path.write_bytes(b'')",
        "csv.reader(open(p))",
        "np.load(f)",
        "tomllib.load(f)",
        "Path('x').resolve()",
        "Path.cwd()",
        "io.open(p)",
        "from io import FileIO",
    ],
)
def test_the_scan_finds_io(source: str) -> None:
    assert violations(source)


@pytest.mark.parametrize(
    "source",
    [
        "Path(root) / relative",
        "path.is_absolute()",
        "deployment.resolve('pki/ca.pem')",
        "csv.reader(io.StringIO(text))",
        "from io import StringIO",
        "msgspec.toml.decode(raw, type=Deployment)",
        "text.replace('a', 'b')",
    ],
)
def test_the_scan_lets_pure_code_pass(source: str) -> None:
    assert violations(source) == []
