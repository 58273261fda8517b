"""Every device spec a user is shown parses: README, docs, deployments, ``--help`` and ``reader list``.

A spec example is found three ways: a ``roomsense`` command line in a fenced block, parsed by the real
CLI (its ``--reader``/``--master``/``--terminal`` values and the ``reader scan`` SPEC); a value of a
spec flag written in prose (``--reader R1=…``) or in a spec option's help (``R1=…``); and any token
``<driver>:<url>`` whose driver is registered, or that looks like a device URL (``name://…``) of a
scheme that is neither pyserial's nor a network's. Each is parsed with ``parse_spec`` of its kind:
the flag's, the command's or the deployment table's; a spec in prose may be of any kind.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import shlex
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from roomsense.agents.cli import build_parser, main
from roomsense.agents.runtime.devices import KINDS, DeviceKind, ReaderSpecError, known_drivers, parse_spec

ROOT = Path(__file__).resolve().parents[3]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
DEPLOYMENTS = sorted((ROOT / "deployments").glob("**/*.toml"))

FLAG_KINDS: dict[str, DeviceKind] = {"--reader": "reader", "--master": "master", "--terminal": "terminal"}
COMMAND_KINDS: dict[tuple[str, ...], DeviceKind] = {
    ("agent", "object"): "reader",
    ("agent", "floor"): "master",
    ("agent", "location"): "terminal",
    ("reader", "list"): "reader",
    ("reader", "scan"): "reader",
    ("reader", "simulate"): "reader",
}
TABLE_KINDS: dict[str, DeviceKind] = {"objects": "reader", "floors": "master", "terminals": "terminal"}
NOT_DEVICES = {
    *("loop", "socket", "rfc2217", "spy", "hwgrep", "alt", "cp2110"),  # pyserial's own URLs
    *("http", "https", "ws", "wss", "tcp", "udp", "tls", "quic", "file", "sqlite", "postgresql", "postgres"),
}
"""URL schemes that are not device specs when they stand alone."""

_STOP = r"\s`'\"()\[\],;<>"
_TOKEN = re.compile(
    rf"(?<![\w/.:-])([A-Za-z][A-Za-z0-9_-]*):(//[^{_STOP}]*|/[^{_STOP}]*|[a-z][a-z0-9+.-]*://[^{_STOP}]*|COM\d+)"
)
_FLAG_VALUE = re.compile(rf"(--reader|--master|--terminal)[ =]([^{_STOP}]+)")
_NAMED = re.compile(rf"(?<![\w?&-])([A-Za-z][A-Za-z0-9_-]*)=([^{_STOP}]+)")
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z_-]*$")


@dataclass(frozen=True)
class Example:
    where: str
    spec: str
    kind: DeviceKind | None
    """``None``: prose, any kind will do."""


def _clean(spec: str) -> str:
    return spec.rstrip(".:;!")


def _driver_names() -> set[str]:
    return {name for kind in KINDS for name in known_drivers(kind)}


def tokens(text: str, where: str, kind: DeviceKind | None) -> Iterator[Example]:
    """``<driver>:<url>`` tokens and ``--flag NAME=SPEC`` values in ``text``."""
    drivers = _driver_names()
    for match in _TOKEN.finditer(text):
        name, rest = match.groups()
        if name.lower() in drivers or (rest.startswith("//") and name.lower() not in NOT_DEVICES):
            yield Example(where, _clean(match.group(0)), kind)
    for match in _FLAG_VALUE.finditer(text):
        flag, value = match.groups()
        _, sep, spec = value.partition("=")
        if sep and not _PLACEHOLDER.match(spec):
            yield Example(where, _clean(spec), FLAG_KINDS[flag])


def named_values(text: str, where: str, kind: DeviceKind) -> Iterator[Example]:
    """The SPEC of every ``NAME=SPEC`` in a spec option's help (``R1=…``), leaving out the metavariables."""
    for match in _NAMED.finditer(text):
        spec = _clean(match.group(2))
        if not _PLACEHOLDER.match(spec):
            yield Example(where, spec, kind)


def failures(examples: list[Example]) -> list[str]:
    """What does not parse, as ``where: spec (kind): error``."""
    wrong: list[str] = []
    for example in dict.fromkeys(examples):
        kinds = KINDS if example.kind is None else (example.kind,)
        errors: list[str] = []
        for kind in kinds:
            try:
                parse_spec(example.spec, kind)
                break
            except ReaderSpecError as exc:
                errors.append(str(exc))
        else:
            wrong.append(f"{example.where}: {example.spec!r} ({example.kind or 'any kind'}): {'; '.join(errors)}")
    return wrong


# ---------------------------------------------------------------- where the examples are


def _subcommands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subcommands(sub, (*path, name))
            return
    yield path, parser


def _spec_actions(parser: argparse.ArgumentParser) -> Iterator[argparse.Action]:
    for action in parser._actions:
        if "SPEC" in str(action.metavar or ""):
            yield action


def _command_kind(path: tuple[str, ...], action: argparse.Action) -> DeviceKind:
    for flag in action.option_strings:
        if flag in FLAG_KINDS:
            return FLAG_KINDS[flag]
    return COMMAND_KINDS[path]


COMMANDS = list(_subcommands(build_parser()))


def command_line_examples(line: str, where: str) -> Iterator[Example]:
    """The specs a ``roomsense …`` command line passes, as the CLI itself parses them."""
    try:
        argv = shlex.split(line, comments=True)[1:]
        with contextlib.redirect_stderr(io.StringIO()):  # a line that is no command is not a spec example
            args = build_parser().parse_args(argv)
    except (ValueError, SystemExit):
        return
    path = tuple(word for word in argv if not word.startswith("-"))
    for command, parser in COMMANDS:
        if path[: len(command)] != command:
            continue
        for action in _spec_actions(parser):
            kind = _command_kind(command, action)
            values = getattr(args, action.dest, None) or []
            for value in [values] if isinstance(values, str) else values:
                spec = value.partition("=")[2] if action.option_strings else value
                yield Example(where, spec or value, kind)


def markdown_examples(path: Path) -> list[Example]:
    found: list[Example] = []
    fenced = False
    for number, line in enumerate(path.read_text().splitlines(), 1):
        where = f"{path.relative_to(ROOT)}:{number}"
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        command = line.strip().removeprefix("$ ")
        if fenced and command.startswith("roomsense "):
            found.extend(command_line_examples(command, where))
        found.extend(tokens(line, where, None))
    return found


def _toml_specs(value: Any, path: tuple[str, ...]) -> Iterator[tuple[tuple[str, ...], str]]:
    if isinstance(value, dict):
        for key, item in value.items():
            if key == "spec" and isinstance(item, str):
                yield path, item
            else:
                yield from _toml_specs(item, (*path, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _toml_specs(item, (*path, str(index)))


def deployment_examples(path: Path) -> list[Example]:
    text = path.read_text()
    where = str(path.relative_to(ROOT))
    found: list[Example] = []
    for table, spec in _toml_specs(tomllib.loads(text), ()):
        kind = table[2:] if table[:1] == ("rooms",) else table  # a building's rooms hold the same tables
        assert kind[0] in TABLE_KINDS, f"{where}: a spec under {'.'.join(table)}, a table of no device kind"
        found.append(Example(f"{where}: {'.'.join(table)}.spec", spec, TABLE_KINDS[kind[0]]))
    for number, line in enumerate(text.splitlines(), 1):
        _, hash_sign, comment = line.partition("#")
        if hash_sign:
            found.extend(tokens(comment, f"{where}:{number}", None))
    return found


def help_examples(path: tuple[str, ...], parser: argparse.ArgumentParser) -> list[Example]:
    where = f"roomsense {' '.join(path)} --help"
    found = list(tokens(parser.format_help(), where, COMMAND_KINDS.get(path)))
    for action in _spec_actions(parser):
        found.extend(named_values(action.help or "", where, _command_kind(path, action)))
    return found


# ---------------------------------------------------------------- the tests


@pytest.fixture(autouse=True)
def wide_help(monkeypatch: pytest.MonkeyPatch) -> None:
    """argparse wraps help at the terminal's width (and at hyphens): one line per option, unbroken."""
    monkeypatch.setenv("COLUMNS", "1000")


@pytest.mark.parametrize("path", DOCS, ids=lambda path: str(path.relative_to(ROOT)))
def test_doc_examples_parse(path: Path) -> None:
    assert failures(markdown_examples(path)) == []


def test_the_readme_shows_specs_of_every_form() -> None:
    specs = {example.spec for example in markdown_examples(ROOT / "README.md")}
    assert {"rdm6300:///dev/ttyUSB0", "feig:///dev/ttyUSB1?address=255", "rdm6300:loop://", "sim://"} <= specs


@pytest.mark.parametrize("path", DEPLOYMENTS, ids=lambda path: str(path.relative_to(ROOT)))
def test_deployment_specs_parse(path: Path) -> None:
    assert failures(deployment_examples(path)) == []


def test_deployments_show_specs() -> None:
    found = [example for path in DEPLOYMENTS for example in deployment_examples(path)]
    assert any(example.kind == "master" for example in found), "the floor deployment names its masters"
    assert any(example.spec == "rdm6300:///dev/ttyUSB0" for example in found), "comments show hardware specs"


@pytest.mark.parametrize(("path", "parser"), COMMANDS, ids=[" ".join(path) for path, _parser in COMMANDS])
def test_help_examples_parse(path: tuple[str, ...], parser: argparse.ArgumentParser) -> None:
    examples = help_examples(path, parser)
    if list(_spec_actions(parser)):
        assert examples, f"roomsense {' '.join(path)} takes a spec: its help shows one"
    assert failures(examples) == []


def test_reader_list_specs_parse(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reader", "list", "--json"]) == 0
    drivers = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    examples = [Example(f"reader list: {entry['driver']}", entry["spec"], "reader") for entry in drivers]
    assert {entry["driver"] for entry in drivers} >= {"rdm6300", "feig", "sim"}
    assert failures(examples) == []


def test_the_finder_catches_examples_that_do_not_parse() -> None:
    help_text = "reader spec overriding the deployment's (e.g. R1=/dev/ttyUSB0, R2=sim://); repeatable"
    found = list(named_values(help_text, "help", "reader"))
    assert [example.spec for example in found] == ["/dev/ttyUSB0", "sim://"]
    assert failures(found) == ["help: '/dev/ttyUSB0' (reader): " + _error("/dev/ttyUSB0", "reader")]
    line = "roomsense agent object -d deployments/smart-room --id stand --reader R1=/dev/ttyUSB0  # a reader"
    assert [example.spec for example in command_line_examples(line, "README")] == ["/dev/ttyUSB0"]
    assert [example.spec for example in command_line_examples("roomsense reader scan COM3x", "doc")] == ["COM3x"]
    prose = "run a master with `sim-master://`, or `--master m1=master:///dev/ttyUSB0`, not `http://x/`."
    found = list(tokens(prose, "doc", None))
    assert [example.spec for example in found] == ["sim-master://", "master:///dev/ttyUSB0", "master:///dev/ttyUSB0"]
    assert [example.kind for example in found] == [None, None, "master"]
    assert len(failures(found)) == 1 and "'sim-master://' (any kind)" in failures(found)[0]


def _error(spec: str, kind: DeviceKind) -> str:
    with pytest.raises(ReaderSpecError) as info:
        parse_spec(spec, kind)
    return str(info.value)
